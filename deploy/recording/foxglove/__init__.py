"""The Foxglove layout for a recording or `skyservo view`, and the code that writes it."""
