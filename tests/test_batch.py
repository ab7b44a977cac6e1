"""Batched synthesis and `difface batch`: bit-identical to one-by-one, failures isolated, Dask."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from difface_usd import batch
from difface_usd.engine.api import Edits, Line, synthesize, synthesize_many
from difface_usd.pipeline import process_stage
from helpers_usd import digest_files, tiny_shot, write_wav

SR = 16000


def _wav(seconds, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    env = 0.5 + 0.5 * np.sin(2 * np.pi * rng.uniform(2, 5) * t)
    return ((0.3 * env * np.sin(2 * np.pi * rng.uniform(120, 220) * t)).astype(np.float32), SR)


def _lines(n_frames_head_edit: int | None = None):
    lines = [Line(_wav(s, i), seed=i, samples=2, sampler="ddpm", steps=4, guidance=0.5)
             for i, s in enumerate((1.0, 1.73, 2.4, 0.37))]
    if n_frames_head_edit:
        mask = np.zeros(n_frames_head_edit, bool)
        mask[[3, 20]] = True
        lines[2].edits = Edits(head_values=np.full((n_frames_head_edit, 3), 0.1, np.float32), head_mask=mask)
    return lines


def _assert_same(a, b):
    assert np.array_equal(a.face, b.face) and np.array_equal(a.head, b.head)
    assert a.provenance == b.provenance


@pytest.mark.parametrize("shipped", [False, True])
def test_synthesize_many_is_bit_identical_to_each_line_alone(tiny_model, shipped, monkeypatch):
    """Clips of different lengths (padding past a clip's end must not leak into it through the
    conv trunk), one with head keyframes, share one loop and still give each line's own bits."""
    from difface_usd.engine import api

    monkeypatch.setattr(api, "LOOP_COST_FRAMES", 10**6)            # one loop per part, whatever the lengths
    # The tiny head model samples lines over its 30-frame training window in windows, alone
    # (engine/long_lines.py, tests/test_engine_long_lines.py); here every line goes through the batch.
    monkeypatch.setattr(api, "windows_for", lambda config, n_frames: None)
    model = None if shipped else str(tiny_model)
    lines = _lines(n_frames_head_edit=72)
    seen = []
    together = synthesize_many(lines, model=model, progress=lambda done, total: seen.append(total))
    assert set(seen) == {4 + 4}                                     # one 4-step loop for face, one for head
    assert len({r.face.shape[1] for r in together}) == 4           # four different lengths
    for line, got in zip(lines, together):
        alone = synthesize(line.audio, model=model, seed=line.seed, samples=2, sampler="ddpm", steps=4,
                           guidance=0.5, edits=line.edits)
        _assert_same(got, alone)
        assert np.isfinite(got.face).all() and np.isfinite(got.head).all()
    mask = lines[2].edits.head_mask
    assert np.array_equal(together[2].head[:, mask], np.full((2, 2, 3), 0.1, np.float32))


def test_lines_are_bucketed_by_length_into_few_loops():
    from difface_usd.engine.api import _buckets

    class Plan:
        def __init__(self, n):
            self.n_frames = n

    lengths = [900, 30, 35, 40, 100, 95, 90]
    loops = [[p.n_frames for p, _ in b] for b in _buckets([(Plan(n), None) for n in lengths])]
    assert loops == [[30, 35, 40], [90, 95, 100], [900]]


def _shots(root: Path, lengths=(1.0, 1.6, 2.2)) -> list[Path]:
    return [tiny_shot(root / f"sh{i:03d}", seconds=s) for i, s in enumerate(lengths)]


def _outputs(shots):
    return {str(s): Path(str(s).replace(".usda", ".difface.usdc")).read_bytes() for s in shots}


def _sequential(shots, model):
    for s in shots:
        process_stage(s, model=str(model), sampler="ddpm", steps=4)
    out = _outputs(shots)
    for s in shots:
        os.remove(str(s).replace(".usda", ".difface.usdc"))
    return out


# 3 threads for 3 shots: one call; 2 threads: a finished shot's slot passes to the third, the last
# ones release theirs, and nothing waits for a shot that will not come.
@pytest.mark.parametrize("workers,expected_calls", [(3, [3]), (2, [2, 1])])
def test_local_batch_is_byte_identical_to_sequential_and_reruns_nothing(tmp_path, tiny_model, monkeypatch,
                                                                        workers, expected_calls):
    from difface_usd.engine import api

    shots = _shots(tmp_path)
    expected = _sequential(shots, tiny_model)
    calls = []
    real = api.synthesize_many
    monkeypatch.setattr(api, "synthesize_many", lambda lines, **kw: calls.append(len(lines)) or real(lines, **kw))
    tasks = batch.make_tasks([str(s) for s in shots], model=str(tiny_model), sampler="ddpm", steps=4)
    results = batch.run_local(tasks, workers=workers)
    assert [r.status for r in results] == ["written"] * 3, [r.error for r in results]
    assert calls == expected_calls                       # the shots' lines went through as few calls as threads allow
    assert _outputs(shots) == expected
    again = batch.run_local(tasks, workers=workers)
    assert [r.status for r in again] == ["unchanged"] * 3


def test_local_batch_over_processes_is_byte_identical_and_reports_every_shot(tmp_path, tiny_model):
    """processes=2: the shots are shared out over two spawned worker processes; same bytes as
    sequential runs, each shot reported once (the progress bar's feed), results in task order."""
    shots = _shots(tmp_path)
    expected = _sequential(shots, tiny_model)
    tasks = batch.make_tasks([str(s) for s in shots], model=str(tiny_model), sampler="ddpm", steps=4, force=True)
    reported = []
    results = batch.run_local(tasks, workers=3, processes=2, on_done=reported.append)
    assert [r.stage for r in results] == [t.stage for t in tasks]
    assert [r.status for r in results] == ["written"] * 3, [r.error for r in results]
    assert sorted(r.stage for r in reported) == sorted(t.stage for t in tasks)
    assert len({r.worker for r in results}) == 2                   # two processes did the work
    assert _outputs(shots) == expected


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "difface_cli.main", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def test_bad_shots_each_get_one_line_and_the_others_are_done(tmp_path, tiny_model):
    good = _shots(tmp_path, lengths=(1.0, 1.4))
    broken = tiny_shot(tmp_path / "broken", seconds=1.0)
    (tmp_path / "broken" / "line.wav").write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunk")
    locked = tiny_shot(tmp_path / "locked", seconds=1.0)
    os.chmod(locked.parent, 0o555)                                  # the result cannot be written there
    manifest = tmp_path / "shots.txt"
    manifest.write_text("\n".join([str(good[0]), "missing/shot.usda", str(broken), str(locked), str(good[1])]))
    try:
        run = _cli("batch", "--manifest", manifest, "--model", tiny_model, "--steps", "3", "--json",
                   "--log-dir", tmp_path / "logs", cwd=tmp_path)
    finally:
        os.chmod(locked.parent, 0o755)
    assert run.returncode == 1, run.stderr
    report = json.loads(run.stdout)
    status = {Path(r["stage"]).parent.name + "/" + Path(r["stage"]).name: r for r in report["results"]}
    assert status["sh000/shot.usda"]["status"] == status["sh001/shot.usda"]["status"] == "written"
    if os.geteuid() != 0:                                          # root writes anywhere
        assert "cannot write" in status["locked/shot.usda"]["error"] or "locked" in status["locked/shot.usda"]["error"]
    assert "missing" in status["missing/shot.usda"]["error"]
    assert "line.wav" in status["broken/shot.usda"]["error"]
    for name in ("missing/shot.usda", "broken/shot.usda"):
        assert status[name]["status"] == "failed" and "\n" not in status[name]["error"]
    table = run.stderr
    assert "failed shots" in table and "missing" in table and "broken" in table
    assert len(list((tmp_path / "logs").glob("*.log.json"))) == 5
    assert not list((tmp_path / "broken").glob("*.difface.usdc"))  # nothing written for a failed shot


def test_dead_scheduler_is_one_clear_line_per_shot(tmp_path):
    tasks = batch.make_tasks([str(tmp_path / "a.usda"), str(tmp_path / "b.usda")])
    results = batch.run_dask(tasks, scheduler="tcp://127.0.0.1:9")
    assert [r.status for r in results] == ["failed", "failed"]
    assert all("Dask scheduler tcp://127.0.0.1:9 unreachable" in r.error for r in results)


def test_dask_results_byte_identical_and_a_killed_worker_loses_nothing(tmp_path, tiny_model, monkeypatch):
    """A real LocalCluster on loopback; one worker dies mid-denoising on each shot's first try."""
    pytest.importorskip("distributed")
    shots = _shots(tmp_path)
    expected = _sequential(shots, tiny_model)
    tests_dir = str(Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([tests_dir, os.environ.get("PYTHONPATH", "")]))
    from helpers_farm import die_once_mid_task

    tasks = batch.make_tasks([str(s) for s in shots], model=str(tiny_model), sampler="ddpm", steps=4)
    results = batch.run_dask(tasks, workers=2, runner=die_once_mid_task)
    assert [r.status for r in results] == ["written"] * 3, [r.error for r in results]
    assert all(Path(str(s)).with_suffix(".killed").exists() for s in shots)   # every shot was killed once
    assert _outputs(shots) == expected
    leftovers = [p for p in tmp_path.rglob("*") if ".tmp" in p.name]
    assert not leftovers


def test_default_processes_is_one_per_cpu_up_to_the_cap(monkeypatch):
    monkeypatch.setattr(batch, "available_cpus", lambda: 2)
    assert batch.default_processes() == 2
    monkeypatch.setattr(batch, "available_cpus", lambda: 64)
    assert batch.default_processes() == batch.MAX_DEFAULT_PROCESSES == 8


def test_point_threads_follow_the_process_share(monkeypatch):
    """Per-point work (a bound character's transfer and fold measure) uses every CPU of a lone
    process, the share a batch worker sets, at most $OMP_NUM_THREADS; chunks come back in order."""
    from difface_usd import cpus

    monkeypatch.setattr(cpus, "available_cpus", lambda: 4)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    cpus.set_point_threads(None)
    assert cpus.point_threads() == 4
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert cpus.point_threads() == 1
    cpus.set_point_threads(2)
    try:
        assert cpus.point_threads() == 2
        assert cpus.map_chunks(lambda a, b: (a, b), 10, 4) == [(0, 4), (4, 8), (8, 10)]
    finally:
        cpus.set_point_threads(None)
