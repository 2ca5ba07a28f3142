"""BENCHMARKS.md agrees with itself: each figure its headline tables give is the figure of the
section it links to.

The convention, as the page states it: a headline table is one with a `section` column whose
cells link a section's anchor. Each figure in bold in its `current figure` cell is, word for
word, a cell of the `current` column of that section's first table, and where the row has a
`status` (met, missed, not measured), it is the status the section's `goal` column gives for
those figures. Every other number in a headline cell appears in the section's text. Every
section leads with a table of its current figures, each row with its command, machine and
date, and is linked from a headline row."""
import os
import re

PAGE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "BENCHMARKS.md")
LEAD_COLUMNS = ("figure", "current", "goal", "command", "machine", "date")
STATUSES = ("not measured", "missed", "met")
NUMBER = r"(?<![\w.,])\d(?:[\d,.]*\d)?(?!\w)"


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def plain(cell: str) -> str:
    return " ".join(cell.replace("**", "").split())


def cells(line: str) -> list:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def tables(text: str) -> list:
    """Each table of the text as (header, rows), a row a dict of column name to cell."""
    found, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
            continue
        if len(block) >= 2 and set(block[1]) <= set("|-: "):
            header = [plain(c) for c in cells(block[0])]
            found.append((header, [dict(zip(header, cells(row))) for row in block[2:]]))
        block = []
    return found


def sections(text: str) -> dict:
    """The page's `## ` sections by anchor, each its body."""
    parts = re.split(r"^## (.+)$", text, flags=re.M)
    return {anchor(parts[i]): parts[i + 1] for i in range(1, len(parts), 2)}


def statuses(cell: str) -> set:
    cell, found = plain(cell), set()
    for status in STATUSES:  # "not measured" first, so its words are not read again
        if re.search(rf"\b{status}\b", cell):
            found.add(status)
            cell = re.sub(rf"\b{status}\b", "", cell)
    return found


def problems(text: str) -> list:
    """What disagrees on the page, one line each; empty where it all agrees."""
    found, linked = [], set()
    by_anchor = sections(text)
    headlines = [t for t in tables(text) if "section" in t[0]]
    if not headlines:
        return ["no headline table (a table with a `section` column)"]
    lead_sections = {a for a, body in by_anchor.items() if not any("section" in h for h, _ in tables(body))}
    for header, rows in headlines:
        for row in rows:
            name = plain(row.get("goal") or row.get("benchmark") or "?")
            links = re.findall(r"\]\(#([^)]+)\)", row.get("section", ""))
            if len(links) != 1 or links[0] not in lead_sections:
                found.append(f"{name!r}: its section cell must link one section's anchor, got {links}")
                continue
            linked.add(links[0])
            body = by_anchor[links[0]]
            lead = tables(body)[0][1] if tables(body) else []
            figure_cell = row.get("current figure", "")
            bold = [plain(b) for b in re.findall(r"\*\*(.+?)\*\*", figure_cell)]
            if not bold:
                found.append(f"{name!r}: no figure in bold in its current figure cell")
            matched = []
            for figure in bold:
                rows_of_it = [r for r in lead if plain(r.get("current", "")) == figure]
                if not rows_of_it:
                    found.append(f"{name!r}: {figure!r} is no current figure of #{links[0]}")
                matched += rows_of_it
            for number in re.findall(NUMBER, plain(figure_cell)):
                if not re.search(rf"(?<![\w.,]){re.escape(number)}(?![\w]|[.,]\d)", body):
                    found.append(f"{name!r}: the number {number} is nowhere in #{links[0]}")
            if "status" in header and matched:
                said, given = statuses(row["status"]), set().union(*(statuses(r.get("goal", "")) for r in matched))
                if not said or said != given:
                    found.append(f"{name!r}: status {sorted(said)}, but #{links[0]} gives {sorted(given)}")
    for section in sorted(lead_sections):
        lead = tables(by_anchor[section])
        if not lead or tuple(lead[0][0]) != LEAD_COLUMNS:
            found.append(f"#{section}: its first table must have the columns {LEAD_COLUMNS}")
            continue
        for row in lead[0][1]:
            empty = [c for c in LEAD_COLUMNS if not row.get(c)]
            if empty:
                found.append(f"#{section}: a row without {empty}: {row.get('figure')!r}")
        if section not in linked:
            found.append(f"#{section}: no headline row links it")
    return found


def test_the_headline_figures_are_their_sections_figures():
    found = problems(open(PAGE).read())
    assert found == [], "\n".join(found)


def _first_headline_row(text: str) -> dict:
    return next(r for h, rows in tables(text) if "section" in h for r in rows)


def _another(figure: str) -> str:
    """The figure with its first digit changed."""
    return re.sub(r"\d", lambda m: str((int(m.group()) + 1) % 10), figure, count=1)


def test_a_headline_figure_and_its_section_that_disagree_are_found():
    text = open(PAGE).read()
    row = _first_headline_row(text)
    figure = re.findall(r"\*\*(.+?)\*\*", row["current figure"])[0]
    # the headline moves on, its section does not (the headline's bold is the page's first)
    stale = text.replace(f"**{figure}**", f"**{_another(figure)}**", 1)
    assert any(repr(_another(figure)) in p for p in problems(stale)), problems(stale)
    # the section's figure moves on, the headline stays
    link = re.findall(r"\]\(#([^)]+)\)", row["section"])[0]
    at = next(m.end() for m in re.finditer(r"^## (.+)$", text, flags=re.M) if anchor(m.group(1)) == link)
    cell = text.index(f"| {figure} |", at)
    moved = text[:cell] + f"| {_another(figure)} |" + text[cell + len(figure) + 4:]
    assert any(repr(figure) in p for p in problems(moved)), problems(moved)


def test_a_status_its_section_does_not_give_is_found():
    text = open(PAGE).read()
    row = next(r for h, rows in tables(text) if "status" in h for r in rows if plain(r["status"]) == "missed")
    line = next(ln for ln in text.splitlines() if ln.startswith("|") and row["goal"] in ln)
    wrong = text.replace(line, line.replace("| missed |", "| met |"))
    assert any("status ['met']" in p for p in problems(wrong)), problems(wrong)
