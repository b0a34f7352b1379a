"""The field table drives every stage: a toy label registered at run time travels run -> shard ->
read_sample -> PairDataset item -> synthetic batches -> preview without touching any other module."""
import numpy as np
import pytest
import torch

import labelgen
from labelgen.engine.run import run
from labelgen.engine.run_recipe import load_run_config
from labelgen.fields import FIELDS, Field, LabelOp, contract, register_field, unregister_field
from labelgen.labels import label_keys
from labelgen.report.preview import columns_for, downsample
from labelgen.shards.verify import verify_dataset
from labelgen.testing.train_batches import synthetic_pair
from labelgen.train import PairDataset
from labelgen.train.data.views import view_keys

from .engine.conftest import FAST


def _inverse_depth(depth):
    """toy = 1 / depth where valid, 0 elsewhere: (B, H, W), numpy or torch."""
    xp = torch if isinstance(depth, torch.Tensor) else np
    valid = (depth > 0) & (depth < float("inf"))
    return (xp.where(valid, 1.0 / xp.where(valid, depth, 1.0), 0.0).astype(np.float32)
            if xp is np else torch.where(valid, 1.0 / torch.where(valid, depth, 1.0), 0.0)),


@pytest.fixture
def toy_field():
    field = Field("toy", "float32", "H x W", storage="float32", op=LabelOp(("depth",), ("toy",), _inverse_depth),
                  fill=-1.0, preview=("1/depth", "unit"), doc="inverse depth, a toy label")
    register_field(field)
    yield field
    unregister_field("toy")


def test_a_registered_field_goes_end_to_end(toy_field, demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    config = load_run_config(None, [f"input.manifest={manifest}", f"input.root={root}", "input.kind=manifest",
                                    "engine.scheduler=threads", "engine.workers=1", "output.long_side=64", *FAST])
    run(config, out, progress=False)
    assert verify_dataset(out, deep=True) == []
    assert "toy" in label_keys() and "toy" in contract()

    sample = labelgen.read_sample(out, 0)
    depth = sample["depth"]
    expected = np.where(depth > 0, 1.0 / np.where(depth > 0, depth, 1.0), 0.0)
    np.testing.assert_allclose(sample["toy"], expected, rtol=1e-6)   # stored lossless
    window = labelgen.open_dataset(out).read(0, window=(4, 8, 16, 20))
    np.testing.assert_array_equal(window["toy"], sample["toy"][4:20, 8:28])

    pairs = PairDataset(out, crop=(40, 40), overlap=(0.0, 1.0), grid=(4, 4), scale_range=(0.5, 0.5))
    item = pairs[0]
    toy = item["view0"]["toy"]
    assert toy.shape == (40, 40) and toy.dtype == torch.float32
    assert (toy == -1.0).any()  # a half-size crop of a 48x64 grid leaves the image: filled
    assert set(item["view0"]) == set(view_keys())

    assert synthetic_pair()["view0"]["toy"].eq(-1.0).all()
    assert "1/depth" in [c.title for c in columns_for([downsample(sample)])]


def test_the_table_declares_every_key_of_the_read_contract():
    assert list(FIELDS)[:5] == ["name", "image", "depth", "K", "pose"]
    stored = {f.name for f in FIELDS.values() if f.storage != "derived"}
    assert {"semantic_weight", "sn_vector", "sn_valid"}.isdisjoint(stored)
    assert all(f.op is not None for f in FIELDS.values() if f.storage == "derived")


def test_register_field_refuses_duplicates_and_unknown_inputs():
    with pytest.raises(ValueError, match="already declared"):
        register_field(FIELDS["depth"])
    with pytest.raises(ValueError, match="neither inputs nor declared fields"):
        register_field(Field("bad", "float32", "H x W", op=LabelOp(("curvature",), ("bad",), _inverse_depth)))


def test_the_stability_mask_is_named_only_by_its_op_the_table_and_the_loss():
    from pathlib import Path

    from labelgen.fields import STABILITY_VALID

    repo = Path(__file__).resolve().parents[1]
    allowed = {"labelgen/fields.py", "labelgen/train/losses.py"}  # ops/stability.py names it in prose only
    quoted = (f'"{STABILITY_VALID}"', f"'{STABILITY_VALID}'")
    naming = [str(path.relative_to(repo)) for folder in ("labelgen", "tests") for path in (repo / folder).rglob("*.py")
              if any(q in path.read_text() for q in quoted)]
    assert sorted(set(naming) - allowed) == [], "use labelgen.fields.STABILITY_VALID"
    assert FIELDS["stability"].valid == STABILITY_VALID and STABILITY_VALID in FIELDS
