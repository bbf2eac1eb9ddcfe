"""skyservo services."""
