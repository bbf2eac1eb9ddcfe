"""vehicle_io service: the only process that talks to the vehicle."""
