"""Silhouettes: mask contours and the model outline (the ICP correspondences follow)."""
