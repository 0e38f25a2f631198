"""Quadrotor flight simulator with motion-capture sampling (ground truth for tests)."""

from .flight import Flight

__all__ = ["Flight"]
