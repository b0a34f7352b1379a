"""The install lines agree: the README's test command is what .ci/run runs, and the Dockerfile installs what
pyproject.toml and .ci/run do (no base image can be pulled here, so the Dockerfile is read, not built)."""
import re
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[1]
MOGE_LINE = re.compile(r"pip install --no-deps dlr-moge==\S+ dlr-utils3d==\S+")


def _readme_commands() -> list[str]:
    """The README's indented one-line pip commands (4 spaces, a shell command)."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    return [line.strip() for line in text.splitlines() if line.startswith("    pip install")]


def test_the_readme_installs_the_debian_packages_ci_installs():
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    wanted = {name for names in re.findall(r"wanted\+=\(([^)]*)\)", ci) for name in names.split()}
    assert wanted >= {"slurmctld", "munge", "chromium"}
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    line = next(line for line in readme.splitlines() if "apt-get install" in line and line.startswith("    "))
    assert wanted <= set(line.split()) and "policy-rc.d" in line


def _extras() -> dict[str, list[str]]:
    return tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]


def _self_extras(requirements: list[str]) -> set[str]:
    """The extras named by `labelgen[a,b]` entries of an extra."""
    names = set()
    for requirement in requirements:
        match = re.fullmatch(r"labelgen\[([\w,]+)\]", requirement)
        assert match, f"an aggregate extra holds only labelgen[...] entries: {requirement}"
        names |= set(match.group(1).split(","))
    return names


def test_ci_runs_the_readme_test_command_as_its_last_line():
    tests = [command for command in _readme_commands() if command.endswith("python -m pytest")]
    assert len(tests) == 1, tests
    last = (REPO / ".ci" / "run").read_text(encoding="utf-8").rstrip().splitlines()[-1]
    assert last == tests[0]


def test_the_test_extra_holds_every_optional_part():
    extras = _extras()
    assert _self_extras(extras["test"]) == {"all", "dev"}
    optional = set(extras) - {"all", "test", "dev"}
    assert _self_extras(extras["all"]) == optional, "a new extra must join `all` (Docker, README, CI)"


def test_the_dockerfile_installs_what_ci_does():
    dockerfile = (REPO / "Dockerfile").read_text(encoding="utf-8")
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install ".[all]"' in dockerfile
    assert set(MOGE_LINE.findall(dockerfile)) == set(MOGE_LINE.findall(ci)) == set(
        MOGE_LINE.findall("\n".join(_readme_commands())))
    assert len(set(MOGE_LINE.findall(ci))) == 1


def test_the_dockerfile_ships_docs_and_keeps_caches_off_site_packages():
    dockerfile = (REPO / "Dockerfile").read_text(encoding="utf-8")
    assert re.search(r"^COPY docs ", dockerfile, re.MULTILINE), "error hints cite docs/: the image must carry it"
    env = dict(re.findall(r"(\w+)=(\S+)", " ".join(re.findall(r"^ENV (.*)$", dockerfile, re.MULTILINE))))
    assert env["NUMBA_CACHE_DIR"].startswith("/cache/") and env["HF_HOME"].startswith("/cache/")
    warm = dockerfile.index("labelgen run pipelines/demo.yaml")
    assert warm > dockerfile.index('pip install ".[all]"'), "the kernels are compiled after labelgen is installed"
    for recipe in re.findall(r"pipelines/\w+\.yaml", dockerfile):
        assert (REPO / recipe).is_file(), recipe


def test_the_torch_pin_satisfies_the_package_range():
    dependencies = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]["dependencies"]
    torch = next(d for d in dependencies if d.startswith("torch"))
    low, high = re.fullmatch(r"torch>=([\d.]+),<([\d.]+)", torch).groups()
    pin = tuple(int(part) for part in re.search(r"torch==([\d.]+)", _readme_commands()[0]).group(1).split("."))
    assert tuple(map(int, low.split("."))) <= pin < tuple(map(int, high.split(".")))
