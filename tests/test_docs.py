"""The reference pages lead where they say: every relative link of the README and the docs/
pages leads to a file that exists (docs/metrics.md against the code: tests/test_metric_names.py)."""
import glob
import os
import re

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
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
