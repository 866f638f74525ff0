"""Generalized eigenpairs L phi = lambda M phi: reference solver and certified block Lanczos."""
