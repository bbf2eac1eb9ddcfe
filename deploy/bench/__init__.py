"""The benchmark (`skyservo bench`), the family bench, the latency measurement, and the harness every
measurement tool runs on."""
