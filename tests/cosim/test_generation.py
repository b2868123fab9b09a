"""Generation of synthetic shards: layout, loading, byte determinism, resume, back ends."""

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim.export import ExportIds
from cosim.generation import BatchedReports, ShardTask, generate_shard, report_progress_to
from cosim.pool import START_METHODS, run_tasks
from cosim.simulation import SumoSimulation
from dipa.data.specs import load_spec, parse_spec
from sumo_scenarios.catalog import Route, get_scenario
from sumo_scenarios.errors import ScenarioError
from tests.conftest import pinned_version

pytestmark = pytest.mark.integration


def shard_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_shard_files_manifest_and_loading(tmp_path):
    task = ShardTask("junction_signalised", 2, 0.25, str(tmp_path), warmup_s=30.0)
    result = generate_shard(task)
    assert not result["skipped"]
    folder = tmp_path / "junction_signalised" / "seed_0002"
    assert {p.name for p in folder.iterdir()} == {"vehicle_tracks_000.csv", "pedestrian_tracks_000.csv",
                                                  "manifest.json", "network.net.xml", "map.osm"}
    header = (folder / "vehicle_tracks_000.csv").read_text().splitlines()[0]
    assert header == "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width,agent_subtype,sumo_id"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["seed"] == 2 and manifest["sumo_version"] == pinned_version("eclipse-sumo")
    assert "--seed" in manifest["sumo_options"]
    assert manifest["counts"]["pedestrian_tracks"] > 0 and manifest["demand"]["total_veh_per_h"] == 1200.0
    for scheme in ("sumo", "interaction"):
        tracks, _ = load_spec(parse_spec(f"{scheme}:{tmp_path}"))
        assert set(tracks["scene"]) == {"junction_signalised/seed_0002/000"}
        assert len(tracks) == manifest["counts"]["vehicle_rows"] + manifest["counts"]["pedestrian_rows"]
    assert generate_shard(task)["skipped"]


def test_a_shard_reports_every_simulated_second_of_its_recording(tmp_path):
    puts = []
    generate_shard(ShardTask("t_junction", 0, 0.1, str(tmp_path), warmup_s=5.0), SimpleNamespace(put=puts.append))
    assert sum(puts) == pytest.approx(6.0)      # 0.1 min recorded; the warm-up is not reported
    assert len(puts) < 6                        # a few puts a second of wall time, not one per simulated second


@pytest.mark.parametrize("method", START_METHODS)
def test_pool_workers_report_to_the_queue_they_were_started_with(tmp_path, method):
    queue = mp.get_context("spawn").Queue()      # what `generate` hands its workers for the progress bar
    run_tasks(generate_shard, [ShardTask("t_junction", 0, 0.1, str(tmp_path), warmup_s=5.0)], workers=1,
              worker_initializer=report_progress_to, worker_initargs=(queue,), method=method)
    total = 0.0
    while total < 6.0 - 1e-9:
        total += queue.get(timeout=30)
    assert total == pytest.approx(6.0) and queue.empty()


def test_batched_reports_put_at_most_once_per_interval_and_flush_the_rest():
    puts, now = [], [0.0]
    report = BatchedReports(SimpleNamespace(put=puts.append), 0.1, clock=lambda: now[0])
    for t in (0.05, 0.10, 0.25, 0.30, 0.44, 0.46, 0.50):    # 10 frames of 0.1 s each time
        now[0] = t
        report(10)
    assert puts == [3.0, 3.0]       # at 0.25 s and at 0.46 s, 0.2 s of wall time apart or more
    report.flush()
    report.flush()
    assert puts == [3.0, 3.0, 1.0]  # what came after the last put, once


def test_exported_csv_reads_back_to_the_recorded_table(tmp_path):
    with SumoSimulation("roundabout_1lane", minutes=0.25, warmup_s=20.0) as sim:
        sim.reset(5)
        recorded = sim.run()
    generate_shard(ShardTask("roundabout_1lane", 5, 0.25, str(tmp_path), warmup_s=20.0))
    loaded, _ = load_spec(parse_spec(f"sumo:{tmp_path}"))
    ids = ExportIds.of(recorded)
    recorded = recorded.assign(track_id=ids.track_id(recorded["track_id"].to_numpy()),
                               frame=ids.frame_id(recorded["frame"].to_numpy()))
    cols = ["track_id", "frame", "x", "y", "vx", "vy", "yaw", "length", "width", "agent_type"]
    a = recorded[cols].sort_values(["track_id", "frame"], ignore_index=True)
    b = loaded[cols].sort_values(["track_id", "frame"], ignore_index=True)
    assert (a.to_numpy() == b.to_numpy()).all()     # exact: the recorder rounds as the csv writes


def test_same_seed_same_bytes_in_another_folder(tmp_path):
    for name in ("a", "b"):
        generate_shard(ShardTask("t_junction", 7, 0.25, str(tmp_path / name), warmup_s=20.0))
    assert shard_bytes(tmp_path / "a/t_junction/seed_0007") == shard_bytes(tmp_path / "b/t_junction/seed_0007")


def test_sumo_failure_is_reported_with_sumos_message():
    broken = replace(get_scenario("t_junction"), routes=(Route("nowhere_in", "e_out", "left", 1.0),))
    with pytest.raises(ScenarioError, match="SUMO failed to start for t_junction: The edge 'nowhere_in'"):
        with SumoSimulation(broken, minutes=0.1, warmup_s=1.0) as sim:
            sim.reset(0)


def test_killed_run_resumes_to_the_same_bytes(tmp_path):
    cmd = [sys.executable, "-m", "dipa_sumo.cli", "generate", "--scenario", "roundabout_2lane", "--seeds", "0-1",
           "--minutes", "1.5", "--warmup", "20", "--workers", "1", "--out"]
    proc = subprocess.Popen(cmd + [str(tmp_path / "run")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    first = tmp_path / "run/roundabout_2lane/seed_0000/manifest.json"
    deadline = time.time() + 120
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert first.exists()
    done = {p.name for p in (tmp_path / "run/roundabout_2lane").iterdir() if not p.name.startswith(".")}
    assert "seed_0001" not in done or (tmp_path / "run/roundabout_2lane/seed_0001/manifest.json").exists()
    assert subprocess.run(cmd + [str(tmp_path / "run")], capture_output=True).returncode == 0
    assert subprocess.run(cmd + [str(tmp_path / "fresh")], capture_output=True).returncode == 0
    left = sorted(p.name for p in (tmp_path / "run/roundabout_2lane").iterdir())
    assert left == ["seed_0000", "seed_0001"]                      # no partial staging folder remains
    for seed in ("seed_0000", "seed_0001"):
        assert shard_bytes(tmp_path / "run/roundabout_2lane" / seed) == shard_bytes(
            tmp_path / "fresh/roundabout_2lane" / seed)


def test_forked_and_spawned_workers_write_the_same_bytes(tmp_path):
    # a forked worker starts with its parent's state (random generators included), a
    # spawned one afresh: a shard must depend on its task alone. This process has
    # simulated already, as a benchmark's has when it forks
    generate_shard(ShardTask("t_junction", 5, 0.1, str(tmp_path / "here"), warmup_s=5.0))
    tasks = lambda root: [ShardTask("t_junction", s, 0.2, str(root), warmup_s=10.0) for s in (0, 1)]  # noqa: E731
    for method in START_METHODS:
        run_tasks(generate_shard, tasks(tmp_path / method), workers=2, method=method)
    for seed in ("seed_0000", "seed_0001"):
        assert shard_bytes(tmp_path / "fork/t_junction" / seed) == shard_bytes(tmp_path / "spawn/t_junction" / seed)


@pytest.mark.slow
def test_process_pool_and_ray_give_the_same_shards(tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional 'ray' extra")
    tasks = lambda root: [ShardTask("t_junction", s, 0.2, str(root), warmup_s=10.0) for s in (0, 1)]  # noqa: E731
    run_tasks(generate_shard, tasks(tmp_path / "proc"), backend="process", workers=2)
    # one Ray worker runs both shards: libsumo restarted in a reused process gives the same bytes
    run_tasks(generate_shard, tasks(tmp_path / "ray"), backend="ray", workers=1)
    for seed in ("seed_0000", "seed_0001"):
        assert shard_bytes(tmp_path / "proc/t_junction" / seed) == shard_bytes(tmp_path / "ray/t_junction" / seed)


def test_a_generation_worker_does_not_import_torch():
    # importing torch is most of a spawned worker's start-up, which short shards pay per worker
    code = "import sys, cosim.generation; print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "[]"


def test_ctrl_c_stops_generate_promptly_keeping_finished_shards(tmp_path):
    """Ctrl-C (SIGINT to the terminal's process group) after the first of six shards: the
    command exits with status 130, the finished shard kept, no queued shard started and no
    staging folder left."""
    cmd = [sys.executable, "-m", "dipa_sumo.cli", "generate", "--scenario", "roundabout_2lane", "--seeds", "0-5",
           "--minutes", "1.5", "--warmup", "20", "--workers", "1", "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    first = tmp_path / "run/roundabout_2lane/seed_0000/manifest.json"
    deadline = time.time() + 120
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "interrupted" in err.decode()
    left = sorted(p.name for p in (tmp_path / "run/roundabout_2lane").iterdir())
    assert left[0] == "seed_0000" and not any(p.startswith(".") for p in left)
    assert all((tmp_path / "run/roundabout_2lane" / p / "manifest.json").exists() for p in left)
    assert len(left) <= 2                      # the shard in progress may have finished, no more
