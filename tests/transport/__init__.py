"""The transport layer: the Transport Protocol, the URL handlers (mem://), a sample UDP one."""
