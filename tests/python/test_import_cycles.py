"""The house rule: no Rust file imports another that imports it back (scripts/import_cycles.py).

The checker runs on this repository and must find no cycle; on small trees it makes itself it
must find the cycles planted there, and only those."""

import pathlib
import subprocess
import sys
import textwrap

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "import_cycles.py"


def run(root: pathlib.Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), str(root)], capture_output=True, text=True)


def crate(root: pathlib.Path, name: str, files: dict[str, str], deps: str = "") -> None:
    base = root / "crates" / name
    (base / "src").mkdir(parents=True)
    (base / "Cargo.toml").write_text(f'[package]\nname = "{name}"\n\n[dependencies]\n{deps}\n')
    for rel, text in files.items():
        path = base / "src" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def test_this_repository_has_no_import_cycle():
    out = run(REPO)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "no cycle" in out.stdout


def test_a_cycle_through_a_third_file_is_found_and_named(tmp_path):
    crate(
        tmp_path,
        "demo",
        {
            "lib.rs": "pub mod a;\npub mod b;\npub mod c;\npub mod d;\n",
            "a.rs": "use crate::b::B;\npub struct A;\n",
            "b.rs": "pub struct B;\npub fn f() -> crate::c::C { todo!() }\n",
            "c.rs": "use super::{a::A, b};\npub struct C;\n",
            # d only imports, nothing imports d back: not part of the cycle.
            "d.rs": "// use crate::a::A; is a comment, not an import\npub fn g(_: crate::a::A) {}\n",
        },
    )
    out = run(tmp_path)
    assert out.returncode == 1, out.stdout
    assert "import cycle of 3 files in demo" in out.stdout, out.stdout
    for f in ("a.rs", "b.rs", "c.rs"):
        assert f"crates/demo/src/{f}" in out.stdout
    assert "d.rs ->" not in out.stdout


def test_a_facade_reexport_is_not_an_import_but_a_private_use_of_a_child_is(tmp_path):
    facade = {
        "lib.rs": "pub mod m;\n",
        "m/mod.rs": "pub mod x;\npub use x::X;\n",
        "m/x.rs": "pub struct X;\npub fn here() -> super::X { X }\n",
    }
    crate(tmp_path / "ok", "facade", facade)
    out = run(tmp_path / "ok")
    assert out.returncode == 0, out.stdout
    tied = dict(facade)
    tied["m/mod.rs"] = "pub mod x;\npub use x::X;\npub fn helper() {}\nfn uses() { x::here(); }\n"
    tied["m/x.rs"] = "pub struct X;\npub fn here() -> X { super::helper(); X }\n"
    crate(tmp_path / "tied", "facade", tied)
    out = run(tmp_path / "tied")
    assert out.returncode == 1, out.stdout
    assert "crates/facade/src/m/mod.rs" in out.stdout and "crates/facade/src/m/x.rs" in out.stdout


def test_a_cycle_closed_through_a_dev_dependency_is_found(tmp_path):
    crate(tmp_path, "low", {"lib.rs": ""}, '[dev-dependencies]\nhigh = { path = "../high" }\n')
    crate(tmp_path, "high", {"lib.rs": ""}, 'low = { path = "../low" }\n')
    out = run(tmp_path)
    assert out.returncode == 1, out.stdout
    assert "crate cycle: high <-> low" in out.stdout


@pytest.mark.parametrize("source", ['const S: &str = "use crate::b::B;";', "/* crate::b::B */", "r#\"crate::b::B\"#;"])
def test_paths_in_strings_and_comments_are_not_imports(tmp_path, source):
    crate(tmp_path, "demo", {"lib.rs": "pub mod a;\npub mod b;\n", "a.rs": f"{source}\n", "b.rs": "use crate::a;\n"})
    assert run(tmp_path).returncode == 0
