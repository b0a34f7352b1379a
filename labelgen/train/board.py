"""TensorBoard logging of a run (RUN/tb) through torch.utils.tensorboard; tensorboard is the optional `train`
extra, and a run without it trains on with one warning line."""
from __future__ import annotations

import sys
from pathlib import Path

TB_DIR = "tb"


def open_board(run_dir: Path, enabled: bool):
    """A SummaryWriter on RUN/tb (appending to a resumed run's files), or None when disabled or not installed."""
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        print("labelgen train: warning: tensorboard is not installed, so RUN/tb gets no logs "
              "(pip install 'labelgen[train]', or set train.tensorboard=false)", file=sys.stderr)
        return None
    return SummaryWriter(log_dir=str(Path(run_dir) / TB_DIR))


def write_scalars(board, step: int, scalars: dict[str, float]) -> None:
    for tag, value in scalars.items():
        board.add_scalar(tag, value, step)
