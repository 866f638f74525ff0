"""Per-vertex signatures from eigenpairs: WKS/OWKS, HKS, SI-HKS, GPS, and keypoints."""
