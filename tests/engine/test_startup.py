import gc

import pytest

from labelgen.engine.startup import loading_for_good


@pytest.fixture
def collection_restored():
    enabled = gc.isenabled()
    yield
    gc.unfreeze()  # the frozen objects of this test process go back to the oldest generation
    (gc.enable if enabled else gc.disable)()


def test_no_collection_inside_then_everything_frozen(collection_restored):
    gc.enable()
    before = gc.get_freeze_count()
    with loading_for_good():
        assert not gc.isenabled()
        kept = [[] for _ in range(1000)]
    assert gc.isenabled() and gc.get_freeze_count() >= before + len(kept)


def test_collection_stays_off_when_it_was(collection_restored):
    gc.disable()
    with loading_for_good():
        pass
    assert not gc.isenabled()


def test_a_failing_import_freezes_nothing_and_collection_goes_on(collection_restored):
    gc.enable()
    before = gc.get_freeze_count()
    with pytest.raises(ImportError), loading_for_good():
        import labelgen.no_such_module  # noqa: F401
    assert gc.isenabled() and gc.get_freeze_count() == before


KERNEL_SOURCE = '''import numba


@numba.njit(cache=True)
def twice(x):
    return {factor} * x
'''


@pytest.fixture
def kernel_module(tmp_path, monkeypatch):
    """A module of one numba kernel (cache=True) in a fresh folder, under a name of its own: nothing of it is
    cached yet."""
    import sys

    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / f"kernels_{tmp_path.name}.py"
    path.write_text(KERNEL_SOURCE.format(factor=2))
    yield path
    sys.modules.pop(path.stem, None)


def test_a_module_whose_kernels_are_not_compiled_on_this_machine_is_named(kernel_module):
    import importlib
    import os
    import sys

    from labelgen.engine.startup import uncached_kernel_modules

    name = kernel_module.stem
    assert uncached_kernel_modules([name]) == [name]
    assert sys.modules[name].twice(3) == 6   # compiles and writes the cache
    assert uncached_kernel_modules([name]) == []
    kernel_module.write_text(KERNEL_SOURCE.format(factor=3))   # an upgrade: the cached code is stale
    stat = kernel_module.stat()
    os.utime(kernel_module, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    importlib.reload(sys.modules[name])
    assert uncached_kernel_modules([name]) == [name]
