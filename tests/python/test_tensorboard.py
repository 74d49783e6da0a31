"""TensorBoard event files from `pushbench train` and `pushbench eval`, read by TensorBoard's
own readers: every scalar of metrics.jsonl and timing.jsonl at its step, none twice after a
resume, and a damaged file refused by the record reader's CRC32C check."""

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from tensorboard.backend.event_processing import event_accumulator
from tensorboard.compat.proto import event_pb2
from tensorboard.compat.tensorflow_stub import errors
from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import PyRecordReader_New

TRAIN = ["train", "--config", "tests/fixtures/tiny-dqn.toml", "--seed", "3", "--eval-seeds", "2"]


def log_scalars(run):
    """{(tag, step): value} of every numeric value in the run's JSON logs, as float32."""
    out = {}
    for name in ["metrics.jsonl", "timing.jsonl"]:
        for line in (run / name).read_text().splitlines():
            row = json.loads(line)
            for k, v in row.items():
                if k != "global_step" and isinstance(v, (int, float)) and not isinstance(v, bool):
                    assert (k, row["global_step"]) not in out, f"{name} holds {k} at {row['global_step']} twice"
                    out[(k, row["global_step"])] = np.float32(v)
    return out


def raw_events(path):
    """Every event of one file, through TensorBoard's record reader (it checks each CRC)."""
    reader = PyRecordReader_New(str(path))
    events = []
    while True:
        try:
            reader.GetNext()
        except errors.OutOfRangeError:
            return events
        events.append(event_pb2.Event.FromString(reader.record()))


def board_scalars(run):
    """[(tag, step, value)] of every scalar in RUN/tensorboard/, in file order."""
    files = sorted((run / "tensorboard").glob("events.out.tfevents.*"))
    assert files, f"no event file in {run / 'tensorboard'}"
    out = []
    for f in files:
        events = raw_events(f)
        assert events[0].file_version == "brain.Event:2"
        out += [(v.tag, e.step, np.float32(v.simple_value)) for e in events[1:] for v in e.summary.value]
    return out


def accumulated(folder):
    acc = event_accumulator.EventAccumulator(str(folder), size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    return {(tag, s.step): np.float32(s.value) for tag in acc.Tags()["scalars"] for s in acc.Scalars(tag)}


def test_every_scalar_of_the_logs_reads_back_and_a_flipped_byte_is_refused(repo, pushbench_bin, tmp_path):
    run = tmp_path / "run"
    subprocess.run([pushbench_bin, *TRAIN, "--total-timesteps", "600", "--log-every", "100",
                    "--eval-every", "300", "--checkpoint-every", "300", "--out", run],
                   cwd=repo, check=True, capture_output=True)
    want = log_scalars(run)
    assert ("losses/td_loss", 600) in want and ("eval/success_rate", 300) in want and ("charts/SPS", 100) in want
    assert accumulated(run / "tensorboard") == want
    got = board_scalars(run)
    assert len(got) == len(want)

    # One byte flipped inside a record's data: the record reader refuses the file at it, and
    # the accumulator (which stops at a refused record) no longer sees every scalar.
    (path,) = (run / "tensorboard").glob("events.out.tfevents.*")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / path.name).write_bytes(bytes(data))
    with pytest.raises(errors.DataLossError, match="crc32 check"):
        raw_events(damaged / path.name)
    assert len(accumulated(damaged)) < len(want)


def test_a_resumed_run_writes_no_step_twice(repo, pushbench_bin, tmp_path):
    run = tmp_path / "run"
    args = ["--log-every", "100", "--eval-every", "500", "--checkpoint-every", "500"]
    child = subprocess.Popen([pushbench_bin, *TRAIN, "--total-timesteps", "3000", *args, "--out", run],
                             cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # Interrupted after its first save, with lines logged past it (the resumed run cuts them
    # off and writes them again).
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and child.poll() is None:
        metrics = run / "metrics.jsonl"
        steps = [json.loads(line)["global_step"] for line in metrics.read_text().splitlines()] if metrics.exists() else []
        if (run / "trainer_state.json").exists() and steps and max(steps) >= 700:
            break
        time.sleep(0.005)
    child.send_signal(signal.SIGINT)
    child.wait(timeout=60)
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "interrupted", status
    before = board_scalars(run)
    saved = json.loads((run / "trainer_state.json").read_text())["env_steps"]
    assert max(step for _, step, _ in before) > saved, "nothing past the saved state to cut back"

    subprocess.run([pushbench_bin, "train", "--resume", run, *args], cwd=repo, check=True, capture_output=True)
    got = board_scalars(run)
    keys = [(tag, step) for tag, step, _ in got]
    assert len(keys) == len(set(keys)), "a (tag, step) was written twice"
    want = log_scalars(run)
    assert set(keys) == set(want)
    # SPS is wall-clock; every other value is the deterministic log's.
    assert {k: v for k, v in zip(keys, (v for *_, v in got)) if k[0] != "charts/SPS"} == {
        k: v for k, v in want.items() if k[0] != "charts/SPS"}


def test_no_tensorboard_writes_none_and_a_later_session_fills_it_in(repo, pushbench_bin, tmp_path):
    run = tmp_path / "run"
    subprocess.run([pushbench_bin, *TRAIN, "--total-timesteps", "200", "--log-every", "100", "--eval-every", "0",
                    "--checkpoint-every", "200", "--no-tensorboard", "--out", run],
                   cwd=repo, check=True, capture_output=True)
    assert not (run / "tensorboard").exists()
    # Resuming the (complete) run with event files on writes them from the logs.
    subprocess.run([pushbench_bin, "train", "--resume", run], cwd=repo, check=True, capture_output=True)
    assert accumulated(run / "tensorboard") == log_scalars(run)


def test_eval_writes_the_panel_at_the_checkpoints_step(repo, pushbench_bin, tmp_path):
    run = tmp_path / "run"
    subprocess.run([pushbench_bin, *TRAIN, "--total-timesteps", "300", "--log-every", "100", "--eval-every", "0",
                    "--checkpoint-every", "300", "--out", run], cwd=repo, check=True, capture_output=True)
    for _ in range(2):  # a re-evaluation replaces the file: the step is never there twice
        subprocess.run([pushbench_bin, "eval", "--checkpoint", run, "--panel", "panels/smoke.toml",
                        "--out", run / "eval", "--no-audit"], cwd=repo, check=True, capture_output=True)
    metrics = json.loads((run / "eval" / "metrics.json").read_text())
    got = accumulated(run / "eval" / "tensorboard")
    assert len(list((run / "eval" / "tensorboard").glob("events.out.tfevents.*"))) == 1
    for c in metrics["conditions"]:
        name = c["condition"]
        assert got[(f"panel/{name}/success_rate", 300)] == np.float32(c["success_rate"])
        assert got[(f"panel/{name}/return_mean", 300)] == np.float32(c["return_mean"])
        assert got[(f"panel/{name}/value_bias", 300)] == np.float32(c["value_bias"])
    assert {step for _, step in got} == {300}
