"""The README and the docs site: they build, their links resolve, their numbers are current.

* ``mkdocs build --strict`` fails on a broken link, a missing anchor or a page left out of
  the nav, so building the site into a temporary folder checks every link of ``docs/``.
* The README's results table is generated from the committed reproduction's
  ``renders/paper/summary.json``; when the reproduction changes, the test fails with the
  fresh table, and ``python tests/test_docs.py --write`` puts it in place.
* Paths and dotted names that README and docs cite must exist, so a file moved or renamed
  elsewhere shows up here rather than as a dead reference.
* The README's commands parse with the current command line, its Python example runs, and its
  test command is the one ``.ci/run`` runs.
* The tutorial (``docs/tutorial.md``) runs as printed, in an empty folder: its commands and
  its Python blocks in order, each one's printed output compared with the ``text`` block
  that follows it (numbers to the digits shown).

Run as a script, ``python tests/test_docs.py`` prints the results table and ``--write``
replaces the README's copy.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import contextlib
import io
import math
import re
import shlex
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
TUTORIAL = DOCS / "tutorial.md"
SUMMARY = ROOT / "renders" / "paper" / "summary.json"
TABLE_START = "<!-- results-table:"
TABLE_END = "<!-- /results-table -->"
CASES = ("sliding", "rolling")


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def test_site_builds_strict(tmp_path: Path) -> None:
    """Every page, link and anchor of the site resolves (mkdocs' strict mode)."""
    missing = [m for m in ("mkdocs", "mkdocstrings") if importlib.util.find_spec(m) is None]
    if missing:
        if os.environ.get("CI"):  # CI installs the test extra: a missing mkdocs is a defect
            pytest.fail(f"{', '.join(missing)} not installed on CI (the test extra has them)")
        pytest.skip(f"{', '.join(missing)} not installed: pip install -e '.[docs]' builds the docs")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict",
         "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr + result.stdout
    for page in sorted(DOCS.glob("*.md")):
        built = tmp_path / "site" / ("index.html" if page.stem == "index" else page.stem)
        assert built.exists(), f"{page.name} was not built"


def test_readme_test_command_is_the_ci_command() -> None:
    """The README's test command is, character for character, the one .ci/run runs.

    The default job's command is the script's one top-level (unindented) line that runs
    pytest; indented lines belong to the shell functions of other jobs.
    """
    ci = (ROOT / ".ci" / "run").read_text()
    commands = [ln for ln in ci.splitlines()
                if "pytest" in ln and not ln.startswith(("#", " ", "\t"))]
    assert len(commands) == 1, f".ci/run should run pytest on one top-level line, found {commands}"
    assert commands[0] in README.read_text().splitlines()


def test_readme_links_resolve() -> None:
    """Every relative link and image of the README names a file of the repository."""
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text())
    local = [t for t in targets if "://" not in t]
    assert local, "the README links nothing"
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"README links to missing files: {missing}"


def _code_blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.DOTALL)


def test_readme_commands_parse_with_the_current_command_line() -> None:
    """Every ``snakemj ...`` line of the README's shell blocks is accepted by the parser."""
    from snakemj.cli import build_parser

    lines = [ln.split("#")[0].strip() for block in _code_blocks(README.read_text(), "bash")
             for ln in block.splitlines()]
    commands = [shlex.split(ln)[1:] for ln in lines if ln.startswith("snakemj ")]
    assert len(commands) >= 4, "the README shows the everyday commands"
    for argv in commands:
        try:
            build_parser().parse_args(argv)
        except SystemExit as exc:  # argparse reports a bad option by exiting with status 2
            pytest.fail(f"README command rejected by the parser: snakemj {' '.join(argv)} ({exc})")


def test_readme_python_snippet_runs_and_scores_its_gaits() -> None:
    """The README's Python example runs as printed and scores both of its gaits."""
    (snippet,) = _code_blocks(README.read_text(), "python")
    scope: dict = {}
    exec(compile(snippet, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
    out = scope["out"]
    assert list(out.status) == ["ok", "ok"]
    assert all(p > 0 for p in out.power) and all(v > 0 for v in out.speed)
    assert out.record(0)["power"] == out.power[0]


def _tutorial_steps() -> list[tuple[str, str, str | None]]:
    """The tutorial's ``bash`` and ``python`` blocks in order, each with the ``text`` block
    (its printed output) that follows it, or None."""
    blocks = re.findall(r"```(\w+)\n(.*?)```", TUTORIAL.read_text(), flags=re.DOTALL)
    steps = []
    for k, (language, code) in enumerate(blocks):
        if language in ("bash", "python"):
            after = blocks[k + 1] if k + 1 < len(blocks) else None
            steps.append((language, code, after[1] if after and after[0] == "text" else None))
    return steps


def _number(token: str) -> float | None:
    try:
        return float(token)
    except ValueError:
        return None


def _agrees(printed: str, shown: str) -> bool:
    """Same lines and words; a number agrees to the digits the page shows (or 2e-3 relative)."""
    lines, expected = printed.strip().splitlines(), shown.strip().splitlines()
    if len(lines) != len(expected):
        return False
    for line, want in zip(lines, expected):
        got, wanted = line.split(), want.split()
        if len(got) != len(wanted):
            return False
        for a, b in zip(got, wanted):
            x, y = _number(a), _number(b)
            if x is None or y is None:
                if a != b:
                    return False
                continue
            decimals = len(b.split(".")[1].split("e")[0]) if "." in b else 0
            if not math.isclose(x, y, rel_tol=2e-3, abs_tol=1.5 * 10.0 ** -decimals):
                return False
    return True


def _tutorial_commands(code: str) -> list[list[str]]:
    return [shlex.split(ln)[1:] for ln in code.splitlines() if ln.startswith("snakemj ")]


def _run_command(argv: list[str]) -> str:
    result = subprocess.run([sys.executable, "-m", "snakemj", *argv], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, f"snakemj {' '.join(argv)}: {result.stderr}"
    return result.stdout


def test_tutorial_runs_as_printed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tutorial's commands and Python blocks run in order and print what the page shows.

    The video's command is run by :func:`test_tutorial_video`, which needs OpenGL.
    """
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    steps = _tutorial_steps()
    assert sum(lang == "python" for lang, _, _ in steps) >= 3, "the tutorial shows its code"
    for language, code, shown in steps:
        if language == "bash":
            printed = "".join(_run_command(argv) for argv in _tutorial_commands(code)
                              if argv[0] != "render")
        else:
            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer):
                exec(compile(code, str(TUTORIAL), "exec"), scope)  # noqa: S102 - the page's code
            printed = buffer.getvalue()
        if shown is not None:
            assert _agrees(printed, shown), f"the tutorial shows\n{shown}\nbut this prints\n{printed}"


def test_tutorial_video(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tutorial's ``snakemj render`` command writes its video."""
    from snakemj.output import gl

    try:
        gl.choose_backend()
    except gl.RenderBackendError as exc:
        if os.environ.get("CI"):  # CI installs an EGL stack (.ci/run): never skip there
            pytest.fail(f"no OpenGL back-end on CI: {exc}")
        pytest.skip(f"no OpenGL back-end: {exc}")
    monkeypatch.chdir(tmp_path)
    renders = [argv for _, code, _ in _tutorial_steps()
               for argv in _tutorial_commands(code) if argv[0] == "render"]
    assert renders, "the tutorial films a gait"
    for argv in renders:
        _run_command(argv)
        assert Path(argv[argv.index("--out") + 1]).stat().st_size > 0


def _cited_paths(text: str) -> set[str]:
    """Repository paths in backticks (``snakemj/x.py``, ``renders/paper/report.md``)."""
    found = set()
    for span in re.findall(r"`([^`\s]+)`", text):
        span = span.rstrip(".,:;")
        if re.match(r"(snakemj|scripts|tests|examples|models|renders|docs|\.ci)/", span) and not re.search(
            r"[<>*{}]|\.\.", span
        ):
            found.add(span.split("::")[0])
    return found


def _cited_names(text: str) -> set[str]:
    """Dotted names of the library in backticks (``snakemj.engine.evaluate.evaluate``)."""
    return {m for m in re.findall(r"`(snakemj(?:\.[A-Za-z_][A-Za-z0-9_]*)+)`", text)}


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def test_cited_files_and_names_exist() -> None:
    """Files and library names the README and docs cite exist under those names."""
    missing = []
    for page in _pages():
        text = page.read_text()
        missing += [f"{page.name}: {p}" for p in sorted(_cited_paths(text)) if not (ROOT / p).exists()]
        missing += [f"{page.name}: {n}" for n in sorted(_cited_names(text)) if not _resolves(n)]
    assert not missing, "cited but missing: " + "; ".join(missing)


def test_no_references_outside_the_repository() -> None:
    """README and docs stand alone: no notes files outside the repository, no issue numbers."""
    pattern = re.compile(r"NOTES\.md|STYLE\.md|\bissues? #?[0-9]+", re.IGNORECASE)
    hits = [f"{p.name}: {m.group(0)}" for p in _pages() for m in pattern.finditer(p.read_text())]
    assert not hits, hits


def _g3(x: float) -> str:
    return f"{x:#.3g}".rstrip(".")


def _metrics(m: dict) -> str:
    return f"{_g3(m['mse'])} / {m['di']:.3f} / {_g3(m['s'])}"


def _reported(values: list[float]) -> str:
    mse, di, s = values
    return f"{mse:.3g} / {di:.4f} / {s:.3g}"


def results_table(summary: dict) -> str:
    """The README's results table, from a reproduction's ``summary.json``.

    Args:
        summary: the parsed ``summary.json`` of ``snakemj reproduce``.

    Returns:
        A Markdown table, one column for each friction case and one for the report's value.
    """
    report, cases = summary["report"], summary["cases"]

    def row(label: str, ours, theirs) -> str:
        cells = [cell for f in CASES for cell in (ours(f, cases[f]), theirs(f))]
        return "| " + " | ".join([label, *cells]) + " |"

    def spread(c: dict, method: str) -> str:
        s = c["metrics"][method]["spread"]["mse"]
        return f"{s['mean']:.3g} +- {s['std']:.2g}"

    def slopes(c: dict) -> str:
        return " / ".join(f"{v:.3f}" for v in (c["slopes"]["grid"], c["slopes"]["PA"][0], c["slopes"]["AS"][0]))

    def study(c: dict) -> str:
        return f"{c['study']['pop_size']} x {c['study']['n_gen']}"

    def counts(c: dict) -> str:
        return f"{c['evaluations']['grid']} / {c['evaluations']['AS_per_seed'][0]}"

    def reference(f: str, c: dict) -> str:
        m = c["reference"]["model"]
        return f"{m['points']} / {m['top_speed']:.3g}"

    def igd(f: str, c: dict) -> str:
        t = c["table1_reference"]
        return (f"{t['grid']['igd_plus']:.3g} / {t['AS'][0]['igd_plus']:.3g} / "
                f"{t['AS_archive'][0]['igd_plus']:.3g}")

    def excess(f: str, c: dict) -> str:
        t = c["table1_reference"]
        return (f"{t['grid']['excess_median_pct']:.2f} % / {t['AS'][0]['excess_median_pct']:.2f} %"
                f" / {t['AS_archive'][0]['excess_median_pct']:.2f} %")

    def match(readout: str, metric: str) -> Callable:
        def cell(f: str, c: dict) -> str:
            m = c["budget"]["match_grid9000"][readout][metric]
            if m["evaluations"] is None:
                return f"not reached ({100 * m['reached_share']:.0f} % of resamples)"
            lo, hi = m["ci"]
            return f"{m['evaluations']} ({lo}-{'beyond' if hi is None else hi})"
        return cell

    def floor(f: str, c: dict) -> str:
        b = c["budget"]
        return f"{b['floor']['igd_plus']['48']:.3g} / {b['grid9000']['igd_plus']:.3g}"

    def optimality(f: str, c: dict) -> str:
        k, m = c["reference"]["kinematic"]["optimality"], c["reference"]["optimality"]
        return f"{k['worst_excess_pct']:.2f} % / {m['worst_excess_pct']:.2f} %"

    def slope(f: str, c: dict) -> str:
        s = c["reference"]["slope"]
        w, i = s["whole"], s["interior"]
        if w["value"] is None or i["value"] is None:
            return "n/a"
        return (f"{w['value']:.2f} ({w['spread'][0]:.2f}-{w['spread'][1]:.2f}) / "
                f"{i['value']:.2f} ({i['spread'][0]:.2f}-{i['spread'][1]:.2f})")

    rs, rn = report["study"], report["evaluations"]
    lines = [
        "| | sliding | report | rolling | report |",
        "|---|---|---|---|---|",
        row("known (grid) front points", lambda f, c: str(c["known_front_points"]), lambda f: "-"),
        row("Table 1, PA seed 0: MSE (W) / DI / S",
            lambda f, c: _metrics(c["metrics"]["PA"]["table1"]),
            lambda f: _reported(report["table1"][f]["PA"])),
        row("Table 1, AS seed 0: MSE (W) / DI / S",
            lambda f, c: _metrics(c["metrics"]["AS"]["table1"]),
            lambda f: _reported(report["table1"][f]["AS"])),
        row("MSE over seeds (W), PA / AS",
            lambda f, c: f"{spread(c, 'PA')} / {spread(c, 'AS')}", lambda f: "-"),
        row("slope d(omega)/d(v_x): grid / PA / AS, seed 0", lambda f, c: slopes(c),
            lambda f: f"- / {report['slope']['PA'][f]:g} / {report['slope']['AS'][f]:g}"),
        row("parametrization study stops at", lambda f, c: study(c),
            lambda f: f"{rs['pop_size']} x {rs['n_gen']}"),
        row("simulated gaits: grid / AS per seed", lambda f, c: counts(c),
            lambda f: f"{rn['grid']} / {rn['AS']}"),
    ]
    if all("reference" in cases[f] for f in CASES):
        lines += [
            row("reference front: points / top speed (m/s)", reference, lambda f: "-"),
            row("lowest gait found below it, dense check: kinematic / MuJoCo", optimality,
                lambda f: "-"),
            row("IGD+ to the reference: grid / AS seed 0 population / archive", igd,
                lambda f: "-"),
            row("median power excess over it: grid / AS seed 0 population / archive", excess,
                lambda f: "-"),
            row("IGD+, perfect tracking: best of 48 points on the reference / 9000-gait grid", floor,
                lambda f: "-"),
            row("perfect tracking: NSGA-II simulations to match the grid, IGD+, population (95 % CI)",
                match("population", "igd_plus"), lambda f: "3840 (its claim)"),
            row("perfect tracking: NSGA-II simulations to match the grid, IGD+, archive (95 % CI)",
                match("archive", "igd_plus"), lambda f: "3840 (its claim)"),
            row("perfect tracking: NSGA-II simulations to match the grid, GD+, archive (95 % CI)",
                match("archive", "gd_plus"), lambda f: "-"),
            row("perfect tracking: NSGA-II simulations to match the grid, median excess, archive (95 % CI)",
                match("archive", "excess_median"), lambda f: "-"),
            row("slope on the reference: whole front / interior (spread over speed ranges)",
                slope, lambda f: f"{report['slope']['PA'][f]:g}"),
        ]
    return "\n".join(lines)


def _readme_table(text: str) -> tuple[int, int]:
    """Line span (start, end) of the table between the README's markers."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(TABLE_START)) + 1
    end = lines.index(TABLE_END)
    return start, end


def test_readme_results_table_is_current() -> None:
    """The README's results table equals the one generated from renders/paper/summary.json."""
    fresh = results_table(json.loads(SUMMARY.read_text()))
    lines = README.read_text().splitlines()
    start, end = _readme_table(README.read_text())
    assert "\n".join(lines[start:end]) == fresh, (
        "README's results table is stale; run `python tests/test_docs.py --write`. Fresh table:\n"
        + fresh
    )


def test_results_table_reads_each_case() -> None:
    """The generator puts each case's own numbers in its column (a swapped case would show)."""
    summary = json.loads(SUMMARY.read_text())
    table = results_table(summary).splitlines()
    points = table[2].split(" | ")
    assert points[1] == str(summary["cases"]["sliding"]["known_front_points"])
    assert points[3] == str(summary["cases"]["rolling"]["known_front_points"])


def _write_readme_table() -> None:
    text = README.read_text()
    lines = text.splitlines()
    start, end = _readme_table(text)
    fresh = results_table(json.loads(SUMMARY.read_text())).splitlines()
    README.write_text("\n".join(lines[:start] + fresh + lines[end:]) + "\n")


if __name__ == "__main__":
    if "--write" in sys.argv[1:]:
        _write_readme_table()
    else:
        print(results_table(json.loads(SUMMARY.read_text())))
