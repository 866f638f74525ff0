"""Dissimilarities between global descriptors, PSB retrieval metrics, classical MDS."""
