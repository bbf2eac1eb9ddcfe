"""Measurement studies: each is `python -m deploy.studies.<name>`, a `run(**settings) -> dict` on the shared
harness (deploy/bench/harness.py), writing <name>.json (and .png) into out/<name>/ unless --out says otherwise.

- soak: every process's RSS over a long run of looping real-time flights; PASS when none grows past --tolerance.
- faults: a service or the router SIGKILLed mid-flight: when the vehicle hovers, when it flies again, the goal.
- bandwidth: payload bytes per second on every topic of one vehicle, over a flight or a running stack.
- boc_distance: control's flow-based distance to the Building of Concern against the sim's depth truth.
- control_speed: Policy.step's time in avoid mode (total, CEM, the rest), optionally against another revision.
- flow_decimation: how far control's commands move when the flow field is averaged over k x k blocks.
- security_cost: what TLS, authentication and the access control cost, tls/ over tcp/ ratios (ABBA rounds).
- recording_cost: what recording a flight costs the pipeline, recorded over plain ratios (ABBA rounds).
"""
