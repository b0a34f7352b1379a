# A COLMAP reconstruction (your own SfM, or a MegaDepth scene without its pickled scene_info), read with
# pycolmap (pip install 'labelgen[colmap]'). Default layout, as `colmap image_undistorter` writes it:
# ROOT/sparse, ROOT/images, ROOT/stereo/depth_maps (run patch_match_stereo for the depth maps).
#   labelgen run pipelines/colmap.yaml --root /data/my_scene --out out/my_scene
# MegaDepth scene 0015, no pickle needed:
#   labelgen run pipelines/colmap.yaml --root /data/megadepth --out out/md_0015 \
#       --set input.sparse=Undistorted_SfM/0015/sparse --set input.scene=0015 \
#       --set input.images=phoenix/S6/zl548/MegaDepth_v1/0015/dense0/imgs \
#       --set input.depth=phoenix/S6/zl548/MegaDepth_v1/0015/dense0/depths
input:
  kind: colmap
  sparse: sparse
  images: images
  depth: null                 # default stereo/depth_maps (NAME.geometric.bin, else .photometric.bin)
  scene: null                 # sample names <scene>/<stem>
  min_overlap: 0.1            # pairs: shared 3D points over the points each image sees (D2-Net)
  max_overlap: 1.0
  max_scale_ratio: null       # e.g. 1.5 keeps pairs whose depths differ by at most 1.5x somewhere
  normals: depth              # a reconstruction has no normals of its own
  allow_missing_depth: false  # true keeps images without a depth map (no MVS); needs teachers.normals.model: moge,
                              # whose depth labels them (report.json depth_scale checks it against the model's points)
output:
  long_side: 1024
  shard_size: 64
keypoints:
  enabled: true
engine:
  scheduler: processes
  workers: 2
  device: auto
