"""Running the processes: the launcher, its supervisor, the router, the operator side of a mission, and
the speed limits a cruise speed implies."""
