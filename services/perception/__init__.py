"""Perception service: optical flow and the Building-of-Concern mask."""
