"""Stages: read parent artefacts, decide fresh or stale from the key, compute, write atomically."""
