"""Print every dependency of pyproject.toml (the test extra included) pinned at its declared floor,
one `name==version` a line, for `pip install -c`: .ci/run tests the floors once with it."""

import re
import sys
import tomllib
from pathlib import Path

project = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())["project"]
requirements = project["dependencies"] + [r for extra in project.get("optional-dependencies", {}).values()
                                          for r in extra]
for requirement in requirements:
    match = re.fullmatch(r"([A-Za-z0-9_.\-\[\]]+)\s*>=\s*([0-9][0-9A-Za-z.]*)", requirement.strip())
    if not match:
        sys.exit(f"floors: {requirement!r} has no plain '>=' floor to test")
    name = match.group(1).split("[")[0]
    print(f"{name}=={match.group(2)}")
