"""sim_board package."""
