#!/bin/bash
# Data-parallel GESS training under SLURM: srun starts one `labelgen train` per GPU, and each reads its place
# from SLURM's variables (SLURM_PROCID, SLURM_NTASKS, SLURM_LOCALID; MASTER_ADDR: the step's first node).
#   one node, 4 GPUs:   DATA=out/megadepth RUN_DIR=runs/gess sbatch pipelines/train_gess.sbatch --steps 300000
#   two nodes, 8 GPUs:  DATA=out/megadepth RUN_DIR=runs/gess sbatch --nodes 2 pipelines/train_gess.sbatch ...
# Arguments after the script go to `labelgen train`. train.batch_size is the global batch, whatever the nodes.
# Across allocations: submit it again (or let --requeue do it); with RUN_DIR/checkpoints/last.pt there it adds
# --resume, and the run goes on from its last checkpoint, on as many GPUs as this allocation has.
#SBATCH --job-name=gess-train
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=4
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
#SBATCH --signal=TERM@300
#SBATCH --requeue
#SBATCH --output=%x-%j.out
# --signal: SIGTERM 5 minutes before the time limit; every rank finishes its step, rank 0 checkpoints it.
set -euo pipefail
: "${DATA:?set DATA to a labelgen run output}" "${RUN_DIR:?set RUN_DIR to the run directory}"
resume=()
if [[ -f "$RUN_DIR/checkpoints/last.pt" ]]; then
    resume=(--resume)
fi
export OMP_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
srun --kill-on-bad-exit=1 labelgen train --data "$DATA" --run-dir "$RUN_DIR" --device auto "${resume[@]}" "$@"
