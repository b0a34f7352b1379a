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
