"""The trainer stands apart from the labelling side: importing its loop loads no engine, input reader or
indexer, demo, teacher or eval module (it once loaded some 90 labelgen modules through engine.output_folder)."""
from ..fresh import loaded_after

LABELLING_SIDE = ("labelgen.engine", "labelgen.demo", "labelgen.teachers", "labelgen.io", "labelgen.input_kinds",
                  "labelgen.eval")


def test_the_training_loop_loads_nothing_of_the_labelling_side():
    assert loaded_after("import labelgen.train.loop", LABELLING_SIDE) == []
    assert "labelgen.files.lock" in loaded_after("import labelgen.train.loop", ("labelgen.files",))
