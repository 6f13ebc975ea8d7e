"""host_daemon package."""
