"""owks: optimized wave kernel signature pipeline for deformable 3D shape retrieval."""

__version__ = "0.2.0"
