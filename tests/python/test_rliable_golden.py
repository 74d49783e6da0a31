"""tests/golden/rliable_golden.json is what the pinned rliable computes now.

The Rust report reproduces that fixture (crates/report/tests/rliable_golden.rs); this test
re-runs the script that wrote it with the rliable of python/requirements.txt, so the fixture
cannot drift from rliable (a changed pin or a hand-edited value fails here).
"""

import importlib.util
import json
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "golden" / "rliable_golden.json"
SCRIPT = REPO / "tests" / "golden" / "make_rliable_golden.py"


def _script():
    spec = importlib.util.spec_from_file_location("make_rliable_golden", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fixture_is_what_pinned_rliable_gives_now():
    pinned = {}
    for line in (REPO / "python" / "requirements.txt").read_text().splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.split("==")
            pinned[name.strip().lower()] = version.strip()
    want = json.loads(FIXTURE.read_text())
    for package, version in want["versions"].items():
        assert pinned.get(package) == version, (
            f"{FIXTURE.name} was written with {package} {version}; python/requirements.txt pins "
            f"{pinned.get(package)}"
        )
    got = json.loads(json.dumps(_script().golden()))
    assert got["versions"] == want["versions"], "the installed versions are not the pinned ones"
    for g, w in zip(got["cases"], want["cases"], strict=True):
        assert g == w, (
            f"{FIXTURE}: case {w['name']!r} is not what rliable gives now; regenerate with "
            f"`python tests/golden/make_rliable_golden.py > tests/golden/rliable_golden.json` "
            f"and check why it moved"
        )
    assert got == want
