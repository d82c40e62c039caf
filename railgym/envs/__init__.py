"""Gymnasium environments: ``railgym/ReAdhesion-v0`` (single) and its native vector env."""

from railgym.envs.readhesion import ReAdhesionEnv

__all__ = ["ReAdhesionEnv"]
