"""Only the long description: README.md with its relative links made absolute, so that it renders off the repository
(PyPI, a wheel's metadata). Everything else is in setup.cfg."""

import re
from pathlib import Path

from setuptools import setup

REPOSITORY = "https://github.com/sb3-aen/sb3-aen"


def absolute_links(markdown: str) -> str:
    """``[text](docs/x.md)`` -> the page on the repository; images -> their raw file. Absolute URLs and anchors stay."""

    def fix(match: re.Match) -> str:
        bang, text, target = match.group(1), match.group(2), match.group(3)
        if re.match(r"^[a-z]+:|^#", target):
            return match.group(0)
        base = f"{REPOSITORY}/raw/main/" if bang else f"{REPOSITORY}/blob/main/"
        return f"{bang}[{text}]({base}{target})"

    return re.sub(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)", fix, markdown)


if __name__ == "__main__":  # what setuptools' build backend runs; tests import absolute_links alone
    setup(long_description=absolute_links(Path(__file__).with_name("README.md").read_text(encoding="utf-8")),
          long_description_content_type="text/markdown")
