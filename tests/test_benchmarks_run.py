"""benchmarks/RESULTS.md is what ``python -m benchmarks.run --collect`` makes of the pages.

RESULTS.md drifted from benchmarks/results/*.md while both were edited by hand; these tests
fail when one is edited without the other (no benchmark runs: they only read the pages).
"""

import difflib
import re

from benchmarks.run import HERE, INLINED, RESULTS, as_section, other_pages, rebase_link, render


def test_results_md_is_the_rendered_pages():
    text, rendered = (HERE / "RESULTS.md").read_text(), render()
    diff = "".join(difflib.unified_diff(text.splitlines(True), rendered.splitlines(True),
                                        "RESULTS.md", "render()", n=1))
    assert text == rendered, ("edit the page in benchmarks/results/, then run "
                              "`python -m benchmarks.run --collect`:\n" + diff[:3000])


def test_every_page_is_inlined_or_linked():
    pages = {p.stem for p in RESULTS.glob("*.md")}
    assert set(INLINED) <= pages, f"INLINED names missing pages: {set(INLINED) - pages}"
    assert len(set(INLINED)) == len(INLINED)
    text = render()
    for name in sorted(pages - set(INLINED)):
        assert f"](results/{name}.md)" in text, f"{name}.md is neither inlined nor linked"
    assert set(other_pages()) == pages - set(INLINED)


def test_page_links_resolve_from_the_page():
    """A page's links are relative to results/ (render rebases them for RESULTS.md)."""
    for page in sorted(RESULTS.glob("*.md")):
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            path = target.split("#")[0]
            if path and not re.match(r"[a-z]+:", path):
                assert (RESULTS / path).exists(), f"{page.name} links to missing {target}"


def test_as_section_shifts_headings_and_rebases_links():
    page = ("# Title\n\n## Part\n\n```\n# a comment\n```\n\n"
            "[notes](notes.md) ![plot](../../docs/images/p.png) [web](https://x.org/a.md)\n")
    assert as_section(page) == (
        "## Title\n\n### Part\n\n```\n# a comment\n```\n\n[notes](results/notes.md) "
        "![plot](../docs/images/p.png) [web](https://x.org/a.md)\n")
    assert as_section("## Title\n\n### Part\n").startswith("## Title\n\n### Part")
    assert rebase_link("#anchor") == "#anchor" and rebase_link("../scaling.png") == "scaling.png"
