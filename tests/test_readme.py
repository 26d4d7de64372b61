"""The README's facts, checked where they are numbers.

* README.md starts with the two commands a newcomer needs on a fresh machine (CI runs the
  set-up line and the test command as written, ``.ci/run``) and stays a short tour
  (at most ``MAX_LINES`` lines; the results narrative is docs/results.md).
* Its facts table: the number of runs is ``len(reproduce.RUNS)``; the number of tests is
  exactly what ``python -m pytest --collect-only`` collects (so whoever adds or removes
  tests updates the README; the timed test run states its own count, "N passed"); the
  claims reproduced are those of paper_figures/REPORT.md. Every other "N runs" in the
  README and docs/ agrees.
* Every run time stated in README.md and docs/results.md names the machine (cores or CPU)
  and the load it was measured under, in the same sentence or table row.
* docs/results.md's claim counts and its list of claims not reproduced are REPORT.md's.
* The table of ``reproduce.py`` options lists exactly the options of ``reproduce.py --help``.
* README.md and docs/ cite no issue numbers and no paths of one machine, and their relative
  links resolve.

The checks are functions of the text (``*_problems``), so they can be run on any version
of the README, e.g. ``git show HEAD:README.md``.
"""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import reproduce

README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.md"
REPORT = ROOT / "paper_figures" / "REPORT.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
MAX_LINES = 120

SETUP = "python -m pip install -r environment.txt"
MAIN_COMMAND = f"{SETUP} && python reproduce.py"
TEST_COMMAND = f"{SETUP} && python -m pytest"

# a run time: "17 min 50 s", "0.2 s", "12.2 ms", "10 to 17 min", "1.7-2.1 min"
DURATION = re.compile(r"(?<![\w./])\d+(?:\.\d+)?\s?(?:h|min|s|ms)\b")
MACHINE = re.compile(r"\b(?:cores?|CPUs?)\b", re.IGNORECASE)
LOAD = re.compile(r"\b(?:load|idle|shared)\b", re.IGNORECASE)
NO_LOAD = re.compile(r"\bload\s+(?:not\s+recorded|unknown|n/a)", re.IGNORECASE)
STATUS_COUNT = re.compile(r"(\d+) (not reproduced|reproduced|not run|error|not measured)\b")


# ---------------------------------------------------------------------------- parsing

def _strip_code(text: str) -> list[str]:
    """The lines of a Markdown text outside code (fenced blocks, indented blocks), code
    lines replaced by blank lines."""
    out, fenced, prev_blank, in_indented = [], False, True, False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            out.append("")
            prev_blank = True
            continue
        indented = line.startswith("    ") and (prev_blank or in_indented)
        in_indented = indented
        out.append("" if fenced or indented else line)
        prev_blank = not line.strip()
    return out


def code_lines(text: str) -> list[str]:
    """The command lines of the indented and fenced code blocks, in order."""
    lines, out, fenced, prev_blank, in_indented = text.splitlines(), [], False, True, False
    for line in lines:
        if line.lstrip().startswith("```"):
            fenced = not fenced
            prev_blank = True
            continue
        indented = line.startswith("    ") and (prev_blank or in_indented)
        in_indented = indented
        if (fenced or indented) and line.strip():
            out.append(line.strip())
        prev_blank = not line.strip()
    return out


def units(text: str) -> list[str]:
    """The text cut into the units a fact must be complete in: each table row, and each
    sentence of the prose (list items and paragraphs apart)."""
    out, para = [], []

    def flush():
        if para:
            joined = " ".join(para)
            out.extend(s for s in re.split(r"(?<=[.!?])\s+(?=[A-Z`*\"'])", joined) if s)
            para.clear()

    for line in _strip_code(text):
        s = line.strip()
        if not s or s.startswith("#"):
            flush()
        elif s.startswith("|"):
            flush()
            if not set(s) <= set("|-: "):
                out.append(s)
        elif re.match(r"[*-] |\d+\. ", s):
            flush()
            para.append(s)
        else:
            para.append(s)
    flush()
    return out


def facts_table(text: str) -> list[list[str]]:
    """The rows (cells) of the table under the heading "## Facts", header excluded."""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "## Facts")
    except StopIteration:
        return []
    rows = []
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        s = line.strip()
        if s.startswith("|") and not set(s) <= set("|-: "):
            rows.append([c.strip() for c in s.strip("|").split("|")])
    return rows[1:]


def fact(text: str, label: str) -> str | None:
    """The value cell of the facts row whose label starts with ``label``."""
    for row in facts_table(text):
        if len(row) >= 2 and row[0].lower().startswith(label):
            return row[1]
    return None


def report_summary(report_text: str) -> dict:
    """REPORT.md's three summary lines: {"summary" | "floquet" | "physical": counts}."""
    keys = {"**Summary:**": "summary", "**HBM with Floquet's verdict:**": "floquet",
            "**Physical (the true motions):**": "physical"}
    out = {}
    for line in report_text.splitlines():
        for head, key in keys.items():
            if line.startswith(head):
                counts = {k: int(n) for n, k in STATUS_COUNT.findall(line)}
                total = re.search(r"of (\d+) claims", line)
                counts["total"] = int(total.group(1)) if total else None
                out[key] = counts
    return out


def section(text: str, heading: str) -> str:
    """The text under ``heading`` (a whole heading line) up to the next heading."""
    lines, out, inside = text.splitlines(), [], False
    for line in lines:
        if line.startswith("#"):
            if inside:
                break
            inside = line.strip() == heading
            continue
        if inside:
            out.append(line)
    return "\n".join(out)


# ---------------------------------------------------------------------------- checks

def start_problems(text: str) -> list[str]:
    """The two commands first, the README short."""
    problems = []
    n = len(text.splitlines())
    if n > MAX_LINES:
        problems.append(f"README has {n} lines (at most {MAX_LINES}: the tour only, the "
                        "results narrative in docs/results.md)")
    first_section = text.split("\n## ", 1)[0]
    if code_lines(first_section)[:2] != [MAIN_COMMAND, TEST_COMMAND]:
        problems.append(f"the README must open (before its first section) with the two "
                        f"commands {MAIN_COMMAND!r} and {TEST_COMMAND!r}, in this order; "
                        f"found {code_lines(first_section)[:2]}")
    return problems


def untimed(text: str) -> list[str]:
    """The sentences / table rows that state a run time without the machine (cores, CPU)
    or without the load it was measured under."""
    return [u for u in units(text)
            if DURATION.search(u)
            and not (MACHINE.search(u) and LOAD.search(u) and not NO_LOAD.search(u))]


def fact_problems(text: str, name: str, expected, source: str) -> list[str]:
    """The facts row ``name`` against the value ``source`` gives (``expected``)."""
    value = fact(text, name)
    if value is None:
        return [f"no facts row '{name}' (a table under '## Facts')"]
    if value != str(expected):
        return [f"facts: {name} = {value!r}, but {source} {expected}"]
    return []


def runs_problems(text: str, n_runs: int) -> list[str]:
    problems = fact_problems(text, "runs", n_runs, "reproduce.RUNS has")
    for m in re.finditer(r"(?<![\w.])(\d+)\s+(?:notebook\s+)?runs?\b", text):
        if int(m.group(1)) != n_runs:
            problems.append(f"{m.group(0)!r}: reproduce.RUNS has {n_runs} runs")
    return problems


def suite_problems(text: str, n_tests: int) -> list[str]:
    return fact_problems(text, "tests", n_tests, "pytest collects")


def claims_problems(readme: str, results: str, report_text: str, not_reproduced: set) -> list:
    problems = []
    summary = report_summary(report_text)
    if "summary" not in summary:
        return ["REPORT.md has no summary line"]
    s = summary["summary"]
    expected = f"{s['reproduced']} of {s['total']}"
    value = fact(readme, "claims")
    if value is None:
        problems.append("no facts row 'claims'")
    elif not value.startswith(expected):
        problems.append(f"facts: claims = {value!r}, REPORT.md: {expected}")
    bullets = {"summary": "* the paper's method", "floquet": "* HBM + Floquet",
               "physical": "* physical"}
    claims_text = section(results, "## The paper's claims")
    items = re.split(r"\n(?=\* )", claims_text)
    for key, start in bullets.items():
        item = next((i for i in items if i.lstrip().startswith(start)), None)
        if item is None:
            problems.append(f"docs/results.md: no bullet {start!r} under 'The paper's claims'")
            continue
        stated = {k: int(n) for n, k in STATUS_COUNT.findall(item)}
        wrong = {k: (n, summary.get(key, {}).get(k)) for k, n in stated.items()
                 if summary.get(key, {}).get(k) != n}
        if not stated or wrong:
            problems.append(f"docs/results.md, {start!r}: stated {stated}, REPORT.md "
                            f"{summary.get(key)}")
    listed = set(re.findall(r"`([a-z0-9_]+)`", section(results, "### Not reproduced")))
    if listed != not_reproduced:
        problems.append(f"docs/results.md, 'Not reproduced': missing "
                        f"{sorted(not_reproduced - listed)}, not so in REPORT.md "
                        f"{sorted(listed - not_reproduced)}")
    return problems


def hygiene_problems(name: str, text: str) -> list[str]:
    problems = []
    for m in re.finditer(r"\bissues?\s*#?\s*\d+|(?<![\w/&])#\d+\b", text, re.IGNORECASE):
        problems.append(f"{name}: an issue number {m.group(0)!r}")
    for m in re.finditer(r"(?<![\w.])/(?:work|home|root|Users|mnt)/\S*", text):
        problems.append(f"{name}: a path of one machine {m.group(0)!r}")
    return problems


# ---------------------------------------------------------------------------- tests

@pytest.fixture(scope="module")
def readme():
    return README.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def results():
    return RESULTS.read_text(encoding="utf-8")


def _whole_suite(config) -> bool:
    """Whether this session collected what ``python -m pytest`` collects: no paths given,
    no selection."""
    opt = config.option
    return (config.args_source == pytest.Config.ArgsSource.TESTPATHS
            and not (opt.keyword or opt.markexpr or opt.deselect or opt.ignore
                     or opt.ignore_glob or getattr(opt, "lf", False)
                     or getattr(opt, "failedfirst", False)))


@pytest.fixture(scope="module")
def n_tests(request):
    """The number of tests ``python -m pytest`` collects: this session's when it is the
    whole suite, else a ``--collect-only`` subprocess's."""
    if _whole_suite(request.config):
        return len(request.session.items)
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_ADDOPTS"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    tail = proc.stdout.strip().splitlines()[-1:] or [""]
    m = re.search(r"(\d+)(?:/(\d+))? tests? collected", tail[0])
    assert proc.returncode == 0 and m and "error" not in tail[0], (
        f"pytest --collect-only failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}"
        f"\n{proc.stderr[-2000:]}")
    return int(m.group(2) or m.group(1))


def test_readme_starts_with_the_two_commands_and_is_short(readme):
    assert start_problems(readme) == []
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text(encoding="utf-8"), (
        "CI (.ci/run) runs the README's test command as written")


def test_number_of_runs(readme, results):
    assert runs_problems(readme, len(reproduce.RUNS)) == []
    for doc in DOCS:
        problems = [p for p in runs_problems(doc.read_text(encoding="utf-8"),
                                             len(reproduce.RUNS)) if "facts" not in p]
        assert problems == [], doc.name


def test_number_of_tests(readme, n_tests):
    assert suite_problems(readme, n_tests) == []


@pytest.mark.parametrize("path", [README, RESULTS], ids=["README.md", "docs/results.md"])
def test_every_run_time_names_machine_and_load(path):
    assert untimed(path.read_text(encoding="utf-8")) == []


def test_claims_are_reports(readme, results):
    from geardyn.pipeline import report
    rows = report.parse_report(REPORT)
    not_reproduced = set(rows.loc[rows["status"].str.contains("not reproduced"), "id"])
    assert claims_problems(readme, results, REPORT.read_text(encoding="utf-8"),
                           not_reproduced) == []


def test_options_table_matches_reproduce_help(readme, capsys):
    """The README's table of options lists exactly the options of ``reproduce.py --help``."""
    with pytest.raises(SystemExit):
        reproduce.parse_args(["--help"])
    options = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", capsys.readouterr().out)) - {"--help"}
    rows = [u for u in units(readme) if re.match(r"\| `--", u)]
    listed = {re.match(r"\| `(--[a-z-]+)", r).group(1) for r in rows}
    assert listed == options, (f"not in the README: {sorted(options - listed)}; "
                               f"not options of reproduce.py: {sorted(listed - options)}")


def link_problems(path: Path) -> list[str]:
    """The relative links and images of a Markdown file whose target does not exist."""
    text = "\n".join(_strip_code(path.read_text(encoding="utf-8")))
    problems = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:|#", target):
            continue
        if not (path.parent / target.split("#")[0]).exists():
            problems.append(f"{path.relative_to(ROOT).as_posix()}: link to {target}")
    return problems


def test_links_resolve():
    assert [p for path in [README] + DOCS for p in link_problems(path)] == []


def test_no_issue_numbers_nor_machine_paths():
    problems = []
    for path in [README] + DOCS:
        problems += hygiene_problems(path.relative_to(ROOT).as_posix(),
                                     path.read_text(encoding="utf-8"))
    assert problems == []


def test_the_checks_catch_what_they_should():
    """The checks themselves, on small made-up texts."""
    assert untimed("The full run takes 17 min 50 s.") != []
    assert untimed("The full run takes 17 min 50 s on 2 cores.") != []
    assert untimed("The full run takes 17 min 50 s on 2 cores, idle.") == []
    assert untimed("| full run | 17 min | 2 cores | load ~2 |") == []
    assert untimed("| full run | 17 min | 2 cores | — |") != []
    assert untimed("| full run | 17 min | 2 cores | load not recorded |") != []
    assert untimed("On 2 cores, idle.\nIt took 3.5 s.") != []   # another sentence
    assert untimed("Exponents of 30-140 1/s. Runs 16 notebooks.") == []
    assert untimed("    python reproduce.py  # 5 min\n") == []   # code
    bad = "# x\n\nRun it:\n\n    python reproduce.py\n\n## Facts\n\n| fact | value |\n|---|---|\n"
    assert start_problems(bad) != []
    good = (f"# x\n\n    {MAIN_COMMAND}\n\nand\n\n    {TEST_COMMAND}\n\n## Facts\n\n"
            "| fact | value | machine | load |\n|---|---|---|---|\n| runs of x | 3 | — | — |\n"
            "| tests collected | 7 | — | — |\n")
    assert start_problems(good) == []
    assert runs_problems(good, 3) == [] and runs_problems(good, 4) != []
    assert runs_problems(good + "\nAll 2 notebook runs.\n", 3) != []
    assert suite_problems(good, 7) == [] and suite_problems(good, 8) != []
    tracker_ref = "see " + "iss" + "ue " + "#" + "12"       # assembled: no such text in the file
    assert hygiene_problems("x", tracker_ref) != []
    assert hygiene_problems("x", "/work/main/x") != []
    assert hygiene_problems("x", "see docs/model.md, section 12, /tmp/out.ipynb") == []
