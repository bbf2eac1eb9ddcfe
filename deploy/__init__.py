"""How skyservo runs: the launcher, the CLI, the router, reports; docker-compose and edge set-up."""
