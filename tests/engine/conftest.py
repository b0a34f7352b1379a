FAST = ["keypoints.num_homographies=2", "output.shard_size=2", "engine.batch_size=2"]
