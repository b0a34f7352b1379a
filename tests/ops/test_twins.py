"""Every registered kernel twin (labelgen.ops.twins) agrees with itself: the numba/OpenCV kernel on numpy
arrays and the torch kernel on tensors (on --device), on depth with holes, NaN, inf and a step, for every
spec option that changes the math. A twin added without a case here fails the test."""
import itertools

import numpy as np
import pytest
import torch

from labelgen.ops.twins import KERNEL_TWINS
from labelgen.spec import LabelSpec

K = np.array([[[50.0, 0, 20], [0, 50.0, 15], [0, 0, 1]]] * 2)


def _depth(seed: int = 0) -> np.ndarray:
    """(2, 30, 40) float32: noisy slanted planes with a step, a hole, NaN, inf and negative depth."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[:30, :40]
    depth = (2.0 + 0.02 * u + 0.01 * v + (u > 25) * 0.7 + rng.normal(0, 0.005, (2, 30, 40))).astype(np.float32)
    depth[0, 5:9, 5:12] = 0.0
    depth[0, 20, 3] = np.nan
    depth[1, 2, 30] = np.inf
    depth[1, 25:28, 10:14] = -1.0
    return depth


def _classes_and_normals():
    rng = np.random.default_rng(1)
    classes = rng.choice(np.array([0, 1, 2, 3, 255], np.uint8), (2, 30, 40))
    normal = rng.normal(size=(2, 30, 40, 3)).astype(np.float32)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return classes, normal, rng.random((2, 30, 40)) > 0.2


SPECS = [LabelSpec(normalize=n, holes=h) for n, h in itertools.product(("minmax", "log", "none"), ("ignore", "unstable"))]

# twin name -> list of (numpy arguments, non-array arguments appended to both calls)
CASES = {
    "percentiles": [((_depth()[0],), ((1.0, 50.0, 99.0),)), ((np.zeros((4, 4), np.float32),), ((1.0,),))],
    "stability": [((_depth(),), (spec,)) for spec in SPECS],
    "normals": [((_depth(), K), ())],
    "normal_valid": [((_depth(),), ())],
    "semantic_vector": [(_classes_and_normals(), (LabelSpec(),)),
                        (_classes_and_normals(), (LabelSpec(class_weights=(0.0, 0.3, 0.7, 1.0)),))],
}


def _to_torch(x, device):
    return torch.as_tensor(x, device=device) if isinstance(x, np.ndarray) and x.shape != (2, 3, 3) else x


def _assert_close(cpu, gpu, where: str):
    if cpu is None or gpu is None:
        assert cpu is None and gpu is None, where
        return
    if isinstance(cpu, (list, tuple)):
        assert len(cpu) == len(gpu), where
        for k, (a, b) in enumerate(zip(cpu, gpu)):
            _assert_close(a, b, f"{where}[{k}]")
        return
    got = gpu.cpu().numpy() if isinstance(gpu, torch.Tensor) else np.asarray(gpu)
    cpu = np.asarray(cpu)
    assert got.shape == cpu.shape and got.dtype == cpu.dtype or np.isscalar(cpu), where
    if cpu.dtype == bool:
        np.testing.assert_array_equal(got, cpu, err_msg=where)
    else:
        np.testing.assert_allclose(got, cpu, atol=1e-5, rtol=1e-5, err_msg=where)


@pytest.mark.parametrize("name", sorted(KERNEL_TWINS))
def test_twin_kernels_agree(name, device):
    twin = KERNEL_TWINS[name]
    assert name in CASES, f"kernel twin {name!r} has no agreement case in tests/ops/test_twins.py"
    for k, (arrays, extra) in enumerate(CASES[name]):
        cpu = twin.cpu(*arrays, *extra)
        gpu = twin.torch(*(_to_torch(a, device) for a in arrays), *extra)
        _assert_close(cpu, gpu, f"{name} case {k}")
        dispatched = twin(*(_to_torch(a, device) for a in arrays), *extra)   # calling picks the torch kernel
        _assert_close(cpu, dispatched, f"{name} case {k} (dispatch)")
