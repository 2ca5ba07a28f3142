"""The reference pages say what the code does: every metric name the code writes is on
docs/metrics.md and every name there is written; every relative link of the README and the
docs/ pages leads to a file that exists."""
import glob
import os
import re

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
PREFIXES = "time|charts|losses|offpolicy|policy|rejected|actors|group|train|eval"
CODE = ("learner", "serving", "actor", "common", "doomfleet")


def names_in_code() -> set:
    names = set()
    for folder in CODE:
        for path in glob.glob(os.path.join(ROOT, folder, "**", "*.py"), recursive=True):
            names |= set(re.findall(rf'"((?:{PREFIXES})/[a-z0-9_]*)', open(path).read()))
    return names


def names_on_the_page() -> set:
    return set(re.findall(rf"`((?:{PREFIXES})/[a-z0-9_]*)", open(os.path.join(ROOT, "docs", "metrics.md")).read()))


def test_every_metric_the_code_writes_is_documented_and_every_documented_one_is_written():
    from protos.messages import REASONS

    code, page = names_in_code(), names_on_the_page()
    # a prefix alone (`actors/`), and rejected/<reason> for a reason tag, are names of a kind, not names
    page = {n for n in page if not n.endswith("/") and not (n.startswith("rejected/") and n[9:] in REASONS)}
    code = {n for n in code if not n.endswith("/")}  # a prefix the code builds names on (f"rejected/{reason}")
    # prefixes the code fills in (rejected/<reason>, eval/action_<BUTTON>) appear as such on both sides
    assert code - page == set(), f"written but not on docs/metrics.md: {sorted(code - page)}"
    assert page - code == set(), f"on docs/metrics.md but written nowhere: {sorted(page - code)}"


def test_relative_links_in_the_readme_and_docs_resolve():
    pages = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "BENCHMARKS.md"),
             *glob.glob(os.path.join(ROOT, "docs", "*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", open(page).read()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not os.path.exists(os.path.join(os.path.dirname(page), target)):
                broken.append(f"{os.path.relpath(page, ROOT)} -> {target}")
    assert not broken, broken
