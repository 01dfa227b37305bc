"""Every relative link of results/README.md points to a file of the repository."""

import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "results"
LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_every_link_of_results_readme_is_a_file():
    text = (RESULTS / "README.md").read_text(encoding="utf-8")
    targets = [t for t in LINK.findall(text) if "://" not in t and not t.startswith("#")]
    assert targets  # the README links its tables
    missing = [t for t in targets if not (RESULTS / t.split("#")[0]).is_file()]
    assert not missing, f"results/README.md links to missing files: {missing}"
