"""`labelgen eval`: relative pose on MegaDepth-1500 (AUC@5/10/20) and HPatches matching (MMA, homography AUC)
for GESS checkpoints, OpenCV baselines and precomputed features."""
