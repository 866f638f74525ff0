"""Mesh checks and repairs, unit-area normalisation, the cotangent Laplacian and lumped mass."""
