"""labelgen/output_layout.py names every file and folder of a run's output folder, and only it does."""
import ast
import subprocess
import sys
from pathlib import Path

from labelgen import output_layout

PACKAGE = Path(output_layout.__file__).parent


def _names() -> dict[str, str]:
    return {key: value for key, value in vars(output_layout).items() if key.isupper() and isinstance(value, str)}


def test_it_imports_nothing_of_labelgen():
    tree = ast.parse(Path(output_layout.__file__).read_text())
    modules = [node.module if node.level == 0 else "." for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    modules += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    assert modules and not [module for module in modules if module == "." or module.startswith("labelgen")]
    code = ("import sys, labelgen; before = set(sys.modules); import labelgen.output_layout; "
            "print(sorted(set(sys.modules) - before))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "['labelgen.output_layout']"


def test_no_other_module_spells_an_output_folder_name_as_a_constant():
    """A module-level NAME = "report.json" (or any other of the layout's names) anywhere else is a second
    definition that can drift from the first."""
    names = set(_names().values())
    twins = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == Path(output_layout.__file__):
            continue
        for node in ast.parse(path.read_text()).body:
            values = node.value.elts if isinstance(node, ast.Assign) and isinstance(node.value, ast.Tuple) else \
                [node.value] if isinstance(node, ast.Assign) else []
            twins += [f"{path.relative_to(PACKAGE)}:{node.lineno} {value.value!r}" for value in values
                      if isinstance(value, ast.Constant) and value.value in names]
    assert twins == []


def test_shard_marker_and_part_files_lie_in_the_shards_folder():
    assert output_layout.shard_filename(7) == "shards/shard-00007.h5"
    assert output_layout.marker_filename(7) == "shards/shard-00007.json"
    assert output_layout.part_filename(7, 1) == "shards/shard-00007.part1.h5"
    assert output_layout.SHARD_OR_MARKER.fullmatch("shard-00007.json")
    assert not output_layout.SHARD_OR_MARKER.fullmatch(Path(output_layout.part_filename(7, 1)).name)
