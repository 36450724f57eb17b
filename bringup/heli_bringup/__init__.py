"""heli_bringup: scenario files, the process supervisor, the MCAP recorder and the in-process reference."""
