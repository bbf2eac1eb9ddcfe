"""Saliency tooling: rendered training data, training, evaluation and the ONNX export.

Only `skyservo saliency` and the tests use these (torch, pybullet, tqdm, matplotlib); the
perception service runs the network from services/perception/saliency/ without any of them.
Imported first, the runtime package sets OpenMP's passive wait before torch loads.
"""
import services.perception.saliency  # noqa: F401
