"""Credentials for Zenoh (`skyservo secrets`) and the rogue client the tests attack the router with."""
