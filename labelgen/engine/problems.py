"""A run report's failures and index problems as `labelgen run`'s summary and `labelgen inspect` count and list
them."""
from __future__ import annotations


def split_index_problems(report: dict) -> tuple[list[dict], list[dict]]:
    """A run report's index problems: (those of one sample each, the others: a whole scene_info or other
    input file refused, a bad pair)."""
    problems = report.get("index_problems", [])
    return [p for p in problems if p.get("name")], [p for p in problems if not p.get("name")]


def failures_words(report: dict) -> str:
    """'N failure(s) (M left out at indexing)', plus the index problems that are no one sample's."""
    left_out, other = split_index_problems(report)
    words = f"{len(report.get('failures', [])) + len(left_out)} failure(s) ({len(left_out)} left out at indexing)"
    return words + (f", {len(other)} index problem(s) of whole files or pairs" if other else "")


def problem_line(problem: dict) -> str:
    """One failure or index problem as the run and inspect list it."""
    where = f" ({problem['path']})" if problem.get("path") else ""
    what = f"failed {problem['name']}" if problem.get("name") else "index problem"
    return f"{what}: [{problem['kind']}] {problem['message']}{where}"


def hint_lines(problems: list[dict]) -> list[str]:
    """The fix of each kind among `problems`, once (every sample refused for one cause shows it once)."""
    hints: dict[str, str] = {}
    for problem in problems:
        if problem.get("hint"):
            hints.setdefault(problem["kind"], problem["hint"])
    return [f"fix [{kind}]: {hint}" for kind, hint in hints.items()]
