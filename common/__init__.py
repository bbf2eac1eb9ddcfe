"""Shared by every skyservo process: messages, key expressions, Zenoh set-up, camera, geometry."""
