# GESS training recipe (paper III.F; MTLDesc/SAMFeat protocol). Every key is checked: a typo fails and
# lists the valid keys. Override any value on the command line: labelgen train ... --set data.crop=256
model:
  backbone: mlsnet        # mlsnet | plain (the MTLDesc-like baseline backbone)
  widths: [24, 48, 96, 192]   # channels at 1, 1/2, 1/4, 1/8 of the input
  depths: [2, 2, 2]       # LSNet-style blocks at 1/2, 1/4, 1/8 (LS conv and RepVGG-DW alternate)
  fused: 128              # channels of the multi-scale fusion at 1/4
  descriptor_dim: 128
  aux_heads: true         # semantic-normal and depth-stability heads (and their three losses)
  utcf: true              # Unified Triple-Cue Fusion (III.D)
  sdak: true              # Semantic-Depth Aware Keypoints (III.E)
  sync_bn: false          # several GPUs: BatchNorm over every rank's batch (SyncBatchNorm; CUDA only)
  # ablations: baseline = {backbone: plain, utcf: false, sdak: false}; +MLSNet = {backbone: mlsnet, ...}
loss:                     # total = sum of weight x term (paper eq. 15)
  det: 1.0
  des: 1.0
  normal: 1.0
  seg: 1.0
  sta: 1.0
  det_pos_weight: 200.0   # weighted BCE positive weight (MTLDesc)
  des_margin: 1.0         # triplet margin
  des_temperature: 15.0   # attention weighting temperature (MTLDesc T)
optim:
  lr: 0.001               # Adam
  weight_decay: 0.0001
  schedule: linear        # linear | cosine (to lr x final_lr_factor at the last step) | step
  final_lr_factor: 0.0    # linear, cosine: lr x this at the last step
  warmup_steps: 0         # linear warmup from 0 first
  step_every: 1000        # step: lr x step_gamma every step_every steps
  step_gamma: 0.1
  grad_clip: 0.0          # global gradient norm limit; 0 = off (the norm is logged either way)
train:
  batch_size: 8           # global batch: split among data-parallel ranks, then into grad_accum micro-batches
  grad_accum: 1           # micro-batches per rank and step
  steps: null             # total steps; null = epochs x (pairs // batch_size)
  epochs: 1
  num_workers: 2
  seed: 0
  checkpoint_every: 500   # RUN/checkpoints/last.pt every N steps and at the end
  keep_last: 0            # also keep the last N of those as step-NNNNNNN.pt
  precision: fp32         # fp32 | bf16 | fp16 (autocast on CUDA; fp16 with a GradScaler)
  log_every: 10           # loss rows reach losses.jsonl/csv and TensorBoard every N steps
  tensorboard: true       # RUN/tb (pip install -e ".[train]")
  val_every: 500          # validation every N steps and at the end, when val names data or a manifest
  val:
    data: null            # held-out labelgen output: mean loss terms of `batches` fixed batches
    batches: 4
    manifest: null        # pose manifest (labelgen index): AUC@5/10/20 as `labelgen eval pose`
    root: null            # the folder the manifest's image paths are relative to
    pairs: null           # default MANIFEST.pairs.jsonl
    resize: 640           # long side of the pose images (null: stored size)
    max_keypoints: 2048
    ransac_px: 0.5
    best: auc@10          # checkpoints/best.pt by auc@5 | auc@10 | auc@20 (highest) or loss (lowest)
data:                     # PairDataset
  crop: 400               # square crop side (multiple of 8)
  grid: 20                # grid x grid correspondences per pair
  overlap: [0.5, 1.0]
  scale_range: [1.0, 1.0]
  flip_prob: 0.0
  homography_prob: 0.0
  depth_rel_tol: 0.1
  not_search_radius: 16.0
