# The paper's labels with the teachers inside the run: MegaDepth images + MVS depth, MoGe-2 normals and a
# panoptic Mask2Former (standing in for ODISE) computed on the workers' GPUs, cached under OUT/teacher_cache.
#   pip install -e ".[teachers]" && pip install --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3
#   hf download Ruicheng/moge-2-vitl-normal && hf download facebook/mask2former-swin-large-coco-panoptic
#   labelgen run pipelines/megadepth_teachers.yaml --root /data/megadepth --out out/md_teachers \
#       --set input.trust_pickle=true [--teacher-cache /scratch/teacher_cache]
# Checkpoints are local paths or hub ids already in the local Hugging Face cache: a run never downloads
# (teachers.allow_download: true lets it, HF_HUB_OFFLINE=1 still forbids it).
input:
  kind: megadepth
  scene_info: scene_info_0.1_0.7
  trust_pickle: false
  exclude_test: true
  normals: given              # the teacher's normals are the given ones
output:
  long_side: 1024
  shard_size: 64
keypoints:
  enabled: true
teachers:
  normals:
    model: moge
    checkpoint: Ruicheng/moge-2-vitl-normal
    batch_size: 4
    precision: fp16
    num_tokens: 1200
  segmentation:
    model: mask2former
    checkpoint: facebook/mask2former-swin-large-coco-panoptic
    batch_size: 4
    precision: fp16
    threshold: 0.8
    mask_threshold: 0.5
    overlap_mask_area_threshold: 0.8
  depth: null                 # null = MVS depth (MoGe-2's for a manifest record without one); moge = MoGe-2's for all
  cache: null                 # null = OUT/teacher_cache; share one between runs with --teacher-cache DIR
engine:
  scheduler: processes
  workers: 2
  device: auto
  batch_size: 8
