"""The wheel stands alone: built with no set-up, installed away from the clone, run there.

What a user does, step by step:
- pip builds the wheel (`pip wheel DIR`, the build `pip install .` runs) from a fresh copy of this
  checkout: its tracked and untracked files, none of the ignored ones, so no .mujoco/, no target/,
  no `./dev setup`. libmujoco comes from the pinned mujoco wheel, a build requirement.
- The wheel is installed into a new venv: a hard-linked copy of this one (the pinned
  dependencies, SB3 and torch included) without its pushbench.
- wheel_smoke.py runs there, from an empty folder, with the copy the wheel was built from renamed
  away and this checkout hidden under an empty tmpfs (a private mount namespace, `unshare -m`):
  `gymnasium.make`, Gymnasium's and SB3's `check_env`, a rollout equal to `pushbench rollout`'s,
  and `pushbench.evaluate` on the smoke panel by name, equal to the binary's (scene and panel
  hash included).
- The sdist is built from the same copy and holds what a build from it needs.

Cost: everything lives in $PUSHBENCH_VENV_CACHE/wheel-test (default ~/.cache/pushbench), and the
copy keeps its path and the files' times, so cargo rebuilds only what changed; the first run
compiles the extension from scratch. The build requirements (maturin, mujoco and theirs) are
fetched from the package index once per requirement list into wheel-test/build-requirements/,
and pip's isolated build installs them from there. PUSHBENCH_SKIP_WHEEL=1 skips these tests on purpose (listed by
`./dev test`).
"""

import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
HERE = pathlib.Path(__file__).resolve().parent
CACHE = pathlib.Path(os.environ.get("PUSHBENCH_VENV_CACHE", pathlib.Path.home() / ".cache" / "pushbench")) / "wheel-test"
ACTIONS = [3, 3, 1, 0, 8, 8, 2, 5, 6, 7, 4, 1, 1, 3, 0, 2, 2, 2, 5, 5]
DATA = ["models/push/scene.xml", "models/push/gripper.urdf", "panels/default.toml", "panels/smoke.toml", "panels/tune.toml"]
BUILD_TIMEOUT_S = 3600
# A user's shell: nothing that points at a clone, a build or a library folder.
USER_ENV = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": os.environ.get("HOME", "/"), "LANG": "C.UTF-8", "PYTHONDONTWRITEBYTECODE": "1"}


def cannot_run(test, opt_out, why):
    """As tests/common/mod.rs: fail, unless `opt_out`=1, then log the skip for `./dev test`."""
    if os.environ.get(opt_out) == "1":
        with open(REPO / "target" / "pushbench-skipped.txt", "a") as f:
            f.write(f"{test}: {why} (opted out with {opt_out}=1)\n")
        pytest.skip(f"{why} ({opt_out}=1)")
    pytest.fail(f"{test} cannot run: {why}. It fails rather than skip silently; set {opt_out}=1 to skip it on purpose")


@pytest.fixture(scope="module", autouse=True)
def wheel_tests_wanted():
    if os.environ.get("PUSHBENCH_SKIP_WHEEL") == "1":
        cannot_run("test_wheel_standalone", "PUSHBENCH_SKIP_WHEEL", "skipped on purpose")
    if CACHE.resolve().is_relative_to(REPO):
        pytest.fail(f"{CACHE} is inside the checkout {REPO}: the standalone run must be able to hide the checkout")
    for tool in ("git", "cargo"):
        if shutil.which(tool) is None:
            cannot_run("test_wheel_standalone", "PUSHBENCH_SKIP_WHEEL", f"`{tool}` is not on PATH")


def fresh_copy(dest):
    """The checkout's tracked and untracked files (not the ignored ones) at `dest`, links kept
    as links and file times kept, so the build there is cargo-incremental across runs."""
    shutil.rmtree(dest, ignore_errors=True)
    listed = subprocess.run(
        ["git", "-C", REPO, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        check=True, capture_output=True,
    ).stdout
    for raw in filter(None, listed.split(b"\0")):
        rel = os.fsdecode(raw)
        src, dst = REPO / rel, dest / rel
        if not os.path.lexists(src):  # deleted in the work tree, not yet in the index
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
    assert not (dest / ".mujoco").exists() and not (dest / "target").exists()


def build_env():
    """The caller's environment minus everything that would point the build at this checkout's
    set-up; cargo's target folder kept in the cache."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_DYNAMIC_LINK_DIR", "LD_LIBRARY_PATH", "PYTHONPATH", "VIRTUAL_ENV")}
    env["CARGO_TARGET_DIR"] = str(CACHE / "target")
    return env


def run(cmd, **kwargs):
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kwargs)
    assert done.returncode == 0, f"{' '.join(map(str, cmd))} exited {done.returncode}\n{done.stdout[-4000:]}\n{done.stderr[-8000:]}"
    return done


@pytest.fixture(scope="module")
def source():
    CACHE.mkdir(parents=True, exist_ok=True)
    src = CACHE / "src"
    shutil.rmtree(CACHE / "src.away", ignore_errors=True)
    fresh_copy(src)
    return src


@pytest.fixture(scope="module")
def build_requirements():
    """pyproject's build requirements (maturin, mujoco==3.17.0) and the package's dependencies,
    with what they need, as wheels in a local folder, fetched once per requirement list: pip's
    build isolation and the sdist's install take them from there, so a run downloads nothing."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    requires = pyproject["build-system"]["requires"] + pyproject["project"]["dependencies"]
    key = hashlib.sha256(json.dumps([requires, sys.version]).encode()).hexdigest()[:16]
    folder = CACHE / "build-requirements"
    if not (folder / f".complete-{key}").is_file():
        shutil.rmtree(folder, ignore_errors=True)
        run([sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "-d", folder, *requires], timeout=BUILD_TIMEOUT_S)
        (folder / f".complete-{key}").touch()
    return folder


@pytest.fixture(scope="module")
def wheel(source, build_requirements):
    out = CACHE / "wheels"
    shutil.rmtree(out, ignore_errors=True)
    run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-index", "--find-links", build_requirements, "-w", out, source],
        cwd=CACHE, env=build_env(), timeout=BUILD_TIMEOUT_S,
    )
    (path,) = out.glob("pushbench-*.whl")
    return path


def mask_command():
    """A command prefix that runs its argument with REPO hidden under an empty tmpfs (a private
    mount namespace), or None when this machine allows no mount namespace."""
    for flags in (["-m"], ["-rm"]):
        probe = ["unshare", *flags, "sh", "-c", 'mount -t tmpfs pushbench-hidden "$1" && test ! -e "$1/Cargo.toml"', "sh", str(REPO)]
        if shutil.which("unshare") and subprocess.run(probe, capture_output=True).returncode == 0:
            return ["unshare", *flags, "sh", "-c", 'mount -t tmpfs pushbench-hidden "$1" && shift && exec "$@"', "sh", str(REPO)]
    return None


def test_the_wheel_carries_the_scene_and_the_panels_and_no_libmujoco(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for rel in DATA:
            assert z.read(f"pushbench/data/{rel}") == (REPO / rel).read_bytes(), rel
    assert not [n for n in names if n.startswith(("models/", "panels/"))], "data outside the package"
    assert not [n for n in names if "libmujoco" in n], "the wheel must use the mujoco wheel's libmujoco"
    # The link came from the build requirement, not from a set-up clone.
    link = CACHE / "target" / "pushbench-mujoco" / "lib" / "libmujoco.so"
    assert link.is_symlink() and link.resolve().name == "libmujoco.so.3.17.0"


@pytest.fixture(scope="module")
def clone_says(pushbench_bin, tmp_path_factory):
    """What this checkout's binary says (computed before the checkout is hidden): a rollout,
    and the scripted policy's metrics.json on the smoke panel."""
    out = tmp_path_factory.mktemp("clone") / "eval"
    rollout = run([pushbench_bin, "rollout", "--seeds", "7", "--actions", ",".join(map(str, ACTIONS))]).stdout
    run([pushbench_bin, "eval", "--policy", "scripted", "--panel", "panels/smoke.toml", "--out", out], cwd=REPO)
    return [json.loads(line) for line in rollout.splitlines()], json.loads((out / "metrics.json").read_text())


def hidden(cmd):
    """`cmd` run with this checkout hidden (see mask_command); fails unless opted out when
    this machine cannot hide it."""
    mask = mask_command()
    if mask is None:
        cannot_run(
            "test_wheel_standalone (hiding the checkout)",
            "PUSHBENCH_SKIP_WHEEL_MASK",
            "`unshare -m` is not allowed here, so the checkout cannot be hidden (the build copy is still moved away)",
        )
        mask = []
    return [*mask, *cmd]


def test_the_installed_wheel_runs_where_no_clone_can_be_reached(wheel, source, clone_says):
    rollout, rust_metrics = clone_says

    base = pathlib.Path(sys.prefix).resolve()
    assert base != pathlib.Path(sys.base_prefix).resolve(), "the tests run in a venv (./dev venv's)"
    venv = CACHE / "venv"
    shutil.rmtree(venv, ignore_errors=True)
    run(["cp", "-al", base, venv])  # hard links: seconds for the 5 GB of pinned packages
    site = venv / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    for old in [site / "pushbench", *site.glob("pushbench-*.dist-info")]:
        shutil.rmtree(old)
    run([venv / "bin" / "python", "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", wheel])

    smoke = CACHE / "smoke"
    shutil.rmtree(smoke, ignore_errors=True)
    (smoke / "run").mkdir(parents=True)
    for helper in ("wheel_smoke.py", "scripted.py", "task_layout.py"):
        shutil.copy(HERE / helper, smoke / helper)
    away = CACHE / "src.away"
    inputs = {
        "seed": 7,
        "actions": ACTIONS,
        "rollout": rollout,
        "rust_metrics": rust_metrics,
        "out": str(smoke / "eval"),
        "unreachable": [str(REPO), str(source), str(away)],
    }
    (smoke / "inputs.json").write_text(json.dumps(inputs))

    os.rename(source, away)  # the clone the wheel was built from is gone for the duration
    try:
        done = run(hidden([venv / "bin" / "python", smoke / "wheel_smoke.py", smoke / "inputs.json"]), cwd=smoke / "run", env=USER_ENV, timeout=900)
    finally:
        os.rename(away, source)
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found["mujoco_version"] == "3.17.0"
    assert pathlib.Path(found["scene"]) == site / "pushbench" / "data" / "models" / "push" / "scene.xml"
    assert pathlib.Path(found["panel_path"]) == site / "pushbench" / "data" / "panels" / "smoke.toml"
    assert found["libmujoco"] == [str(site / "mujoco" / "libmujoco.so.3.17.0")]
    assert found["scene_sha256"] == rust_metrics["provenance"]["scene_sha256"]
    assert found["panel_hash"] == rust_metrics["panel_hash"]


@pytest.fixture(scope="module")
def sdist(source):
    out = CACHE / "sdist"
    shutil.rmtree(out, ignore_errors=True)
    run([sys.executable, "-m", "maturin", "sdist", "-o", out], cwd=source, env=build_env())
    (path,) = out.glob("pushbench-*.tar.gz")
    return path


def test_the_sdist_holds_what_a_build_from_it_needs(sdist):
    with tarfile.open(sdist) as tar:
        members = {m.name.split("/", 1)[1]: m for m in tar.getmembers() if "/" in m.name}
        for rel in DATA:  # the linked data as files
            member = members[f"python/pushbench/data/{rel}"]
            assert member.isfile(), rel
            assert tar.extractfile(member).read() == (REPO / rel).read_bytes(), rel
        for needed in (
            "pyproject.toml", "python/pushbench_build.py", "scripts/setup-mujoco.sh", ".cargo/config.toml", "Cargo.lock",
            "crates/py/build.rs",
        ):
            assert needed in members, f"the sdist has no {needed}"
        assert not [n for n in members if n.startswith((".mujoco/", "target/", ".venv/"))]


SDIST_SMOKE = """
import json, sys
import gymnasium, numpy as np
import pushbench
env = gymnasium.make("pushbench/Push-v1")
env.reset(seed=7)
env.step(0)
metrics = pushbench.evaluate(lambda obs, ids: np.zeros(len(obs), np.int64), name="zeros", panel="smoke", out=sys.argv[1])
print(json.dumps({"file": pushbench.__file__, "scene_sha256": metrics["provenance"]["scene_sha256"],
                  "panel_hash": metrics["panel_hash"], "complete": metrics["complete"]}))
"""


def test_pip_installs_the_sdist_into_a_plain_venv(sdist, build_requirements, clone_says, tmp_path):
    """`pip install pushbench-*.tar.gz` into a new venv with nothing but the package's own
    dependencies, then a short run with the checkout hidden. Slower than the wheel: pip builds
    in a fresh folder, so cargo compiles the workspace's own crates again (their dependencies
    come from the shared target folder)."""
    _, rust_metrics = clone_says
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", venv])
    run(
        [venv / "bin" / "python", "-m", "pip", "install", "--quiet", "--no-index", "--find-links", build_requirements, sdist],
        cwd=tmp_path, env=build_env(), timeout=BUILD_TIMEOUT_S,
    )
    (tmp_path / "run").mkdir()
    done = run(hidden([venv / "bin" / "python", "-c", SDIST_SMOKE, tmp_path / "eval"]), cwd=tmp_path / "run", env=USER_ENV, timeout=600)
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert pathlib.Path(found["file"]).is_relative_to(venv)
    assert found["complete"]
    assert found["scene_sha256"] == rust_metrics["provenance"]["scene_sha256"]
    assert found["panel_hash"] == rust_metrics["panel_hash"]
