"""`labelgen export-model`: the ONNX file in onnxruntime and the TorchScript file in a Python without labelgen give
labelgen's extractor's keypoints and descriptors on the same images."""
import json
import subprocess
import sys
import sysconfig

import numpy as np
import pytest
import torch

from labelgen.cli import main
from labelgen.train.export import extract_batch, load_model

TOP_K, NMS = 300, 2
SIZES = [(37, 50), (64, 48)]  # neither the export's example size nor a multiple of 8


def _images(size, batch):
    return torch.rand(batch, 3, *size, generator=torch.Generator().manual_seed(sum(size) + batch))


def _expected(checkpoint, images):
    return extract_batch(load_model(checkpoint), images, top_k=TOP_K, nms=NMS)


def _assert_same_features(keypoints, scores, descriptors, expected):
    """One image's graph outputs (K,2), (K,), (K,D) against labelgen's extractor: the same keypoints, best first,
    each with its score (within 1e-5) and descriptor (within 1e-4), every other row padding (score -1).

    A random tiny model has plateaus: equal maxima side by side, each a local maximum in torch. Another runtime's
    last float bit can make one of them the only maximum, so a keypoint may be missing on either side only where
    the other side keeps a tie of it (within the NMS window, score within 1e-5); and keypoints whose scores differ
    by float rounding may swap places, so they are compared by position."""
    found = int((scores > 0).sum())
    assert 0 < found < TOP_K and keypoints.shape == (TOP_K, 2) and descriptors.shape == (TOP_K, 16)
    assert (scores[found:] == -1).all() and np.all(np.diff(scores[:found]) <= 0)
    mine = {tuple(point): k for k, point in enumerate(keypoints[:found].tolist())}
    theirs = {tuple(point): k for k, point in enumerate(expected["keypoints"].tolist())}
    for only, one, other, other_scores, one_scores in ((mine.keys() - theirs.keys(), mine, theirs,
                                                         expected["scores"], scores),
                                                        (theirs.keys() - mine.keys(), theirs, mine, scores,
                                                         expected["scores"])):
        for point in only:
            ties = [q for q in other if max(abs(q[0] - point[0]), abs(q[1] - point[1])) <= NMS
                    and abs(other_scores[other[q]] - one_scores[one[point]]) < 1e-5]
            assert ties, f"keypoint {point} (score {one_scores[one[point]]}) has no tie on the other side"
    common = sorted(mine.keys() & theirs.keys())
    assert len(common) >= 0.95 * len(theirs)
    rows, expected_rows = [mine[p] for p in common], [theirs[p] for p in common]
    np.testing.assert_allclose(scores[rows], expected["scores"][expected_rows], atol=1e-5)
    np.testing.assert_allclose(descriptors[rows], expected["descriptors"][expected_rows], atol=1e-4)


@pytest.fixture(scope="module")
def exported(tiny_checkpoint, tmp_path_factory):
    folder = tmp_path_factory.mktemp("exported")
    for fmt, name in (("onnx", "gess.onnx"), ("torchscript", "gess.pt")):
        assert main(["export-model", str(tiny_checkpoint), "--format", fmt, "--out", str(folder / name),
                     "--top-k", str(TOP_K), "--nms", str(NMS)]) == 0
    return folder


@pytest.mark.parametrize("size", SIZES)
def test_the_onnx_file_in_onnxruntime_gives_the_extractors_features(exported, tiny_checkpoint, size):
    import onnx
    import onnxruntime

    session = onnxruntime.InferenceSession(str(exported / "gess.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["image"]
    images = _images(size, batch=2)
    outputs = session.run(["keypoints", "scores", "descriptors"], {"image": images.numpy()})
    for k, expected in enumerate(_expected(tiny_checkpoint, images)):
        _assert_same_features(*(output[k] for output in outputs), expected)
    metadata = {p.key: json.loads(p.value) for p in onnx.load(str(exported / "gess.onnx")).metadata_props}
    assert metadata["opset"] == 18 and metadata["top_k"] == TOP_K and metadata["image_size"] == "dynamic"


RUN_WITHOUT_LABELGEN = """
import importlib.util, json, sys
sys.path.append(sys.argv[1])  # site-packages for torch, without its .pth files (labelgen's editable finder)
assert importlib.util.find_spec("labelgen") is None, "labelgen is importable"
import torch
extra = {"labelgen.json": ""}
model = torch.jit.load(sys.argv[2], _extra_files=extra)
images = torch.load(sys.argv[3])
with torch.no_grad():
    torch.save([model(images[k:k + 1]) for k in range(len(images))] + [model(images)], sys.argv[4])
print(json.loads(extra["labelgen.json"])["top_k"], "labelgen" in sys.modules)
"""


@pytest.mark.parametrize("size", SIZES)
def test_the_torchscript_file_without_labelgen_gives_the_extractors_features(exported, tiny_checkpoint, tmp_path,
                                                                           size):
    images = _images(size, batch=2)
    torch.save(images, tmp_path / "images.pt")
    site = sysconfig.get_paths()["purelib"]
    done = subprocess.run([sys.executable, "-I", "-S", "-c", RUN_WITHOUT_LABELGEN, site, str(exported / "gess.pt"),
                           str(tmp_path / "images.pt"), str(tmp_path / "out.pt")], check=False, cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(TOP_K), "False"]
    *singles, batched = torch.load(tmp_path / "out.pt")
    for k, expected in enumerate(_expected(tiny_checkpoint, images)):
        _assert_same_features(*(output[0].numpy() for output in singles[k]), expected)
        _assert_same_features(*(output[k].numpy() for output in batched), expected)


def test_a_fixed_size_torchscript_export_and_bad_requests(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "fixed.pt"
    assert main(["export-model", str(tiny_checkpoint), "--format", "torchscript", "--out", str(out),
                 "--size", "40", "56", "--top-k", str(TOP_K), "--nms", str(NMS)]) == 0
    assert json.loads(capsys.readouterr().out)["image_size"] == [40, 56]
    images = _images((40, 56), batch=1)
    with torch.no_grad():
        outputs = torch.jit.load(str(out))(images)
    _assert_same_features(*(output[0].numpy() for output in outputs), _expected(tiny_checkpoint, images)[0])

    assert main(["export-model", str(tmp_path / "missing.pt"), "--format", "onnx", "--out", str(out)]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert main(["export-model", str(tiny_checkpoint), "--format", "onnx", "--out", str(out), "--size", "4", "4"]) == 2
    assert "--size H W at least 8 x 8" in capsys.readouterr().err
