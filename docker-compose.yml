# Placeholder: the compose stack (router + four services) is filled in by its own issue.
# Until then run `skyservo stack` or each service with `python -m ...` (see README).
version: "3.8"
services:
  router:
    image: skyservo:latest
    command: ["skyservo", "router", "--listen", "tcp/0.0.0.0:7447"]
