"""TensorBoard logging of a run (RUN/tb) through torch.utils.tensorboard; tensorboard is the optional `train`
extra, and a run without it trains on with one warning line."""
from __future__ import annotations

import sys
from pathlib import Path

TB_DIR = "tb"


def open_board(run_dir: Path, enabled: bool, resumed_at: int | None = None):
    """A SummaryWriter on RUN/tb, or None when disabled or not installed. resumed_at: the checkpoint's step of
    a resumed run; events the interrupted run logged after it are purged (they are logged again)."""
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        print("labelgen train: warning: tensorboard is not installed, so RUN/tb gets no logs "
              "(pip install 'labelgen[train]', or set train.tensorboard=false)", file=sys.stderr)
        return None
    purge = None if resumed_at is None else resumed_at + 1
    return SummaryWriter(log_dir=str(Path(run_dir) / TB_DIR), purge_step=purge)


def write_scalars(board, step: int, scalars: dict[str, float]) -> None:
    for tag, value in scalars.items():
        board.add_scalar(tag, value, step)
