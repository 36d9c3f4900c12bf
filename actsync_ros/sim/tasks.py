"""The tasks the scripted experts cover, and their robosuite environment names.

Kept free of imports so argument parsers can offer the choices without loading numpy or
robosuite.
"""
from __future__ import annotations

__all__ = ["TASKS"]

TASKS: dict[str, str] = {"Lift": "Lift", "Can": "PickPlaceCan", "Square": "NutAssemblySquare"}
