"""A released library's paperwork (issue 39 item 5): licence, URLs, a long description that renders off the
repository, a changelog cut as releases. The wheel itself is built and used outside the checkout by
.ci/outside_checkout.sh (`make test`)."""

from __future__ import annotations

import configparser
import importlib.util
import re

from sb3_aen.version import __version__
from tests.benchmark_modules import ROOT


def _setup_module():
    spec = importlib.util.spec_from_file_location("sb3_aen_setup", ROOT / "setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # __name__ is not "__main__": setup() is not called
    return module


def test_licence_and_urls():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    meta = cfg["metadata"]
    assert meta["license"] == "MIT" and meta["license_files"] == "LICENSE"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert meta["url"].startswith("https://") and "Documentation" in meta["project_urls"]


def test_the_long_description_has_no_relative_links():
    text = _setup_module().absolute_links((ROOT / "README.md").read_text())
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    assert targets and all(re.match(r"^(https?:|#)", t) for t in targets), [t for t in targets if "://" not in t]
    setup = _setup_module()
    assert setup.absolute_links("[a](docs/x.md) ![b](docs/f.png) [c](#y) [d](https://e)") == (
        f"[a]({setup.REPOSITORY}/blob/main/docs/x.md) ![b]({setup.REPOSITORY}/raw/main/docs/f.png) [c](#y) [d](https://e)")


def test_the_changelog_is_cut_as_releases():
    text = (ROOT / "CHANGELOG.md").read_text()
    releases = re.findall(r"^## \[([^\]]+)\]", text, re.M)
    assert releases[0] == "Unreleased" and releases[1] == __version__ == "0.2.0"
    for block in re.split(r"^## ", text, flags=re.M)[1:]:
        headings = re.findall(r"^### (\w+)", block, re.M)
        assert len(headings) == len(set(headings)), f"a subsection repeats in {block.splitlines()[0]}: {headings}"
