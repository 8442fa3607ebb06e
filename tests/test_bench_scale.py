"""make scale: the drive plan and the table (the runs themselves are `make scale` / `make bench`)."""
from __future__ import annotations

from pipeline import bench_scale
from pipeline.synth.scenarios import SCENARIOS


def test_drive_plan_cycles_the_scenarios_with_own_seeds():
    n = len(SCENARIOS)   # one cycle: every example scenario once
    plan = bench_scale.drive_plan(n)
    assert [p[0] for p in plan] == sorted(p[0] for p in plan), "drive ids sort in plan order"
    assert len({p[0] for p in plan}) == n and len({p[2] for p in plan}) == n
    assert {p[1] for p in plan} == set(SCENARIOS)
    assert bench_scale.drive_plan(4) == plan[:4], "a smaller N is a prefix of a larger one"


def test_table_rows():
    rows = [{"n_drives": 1, "wall_s": 20.0, "per_drive_s": 20.0, "marginal_s": None, "cpu_s": 30.0,
             "surfaces_s": 1.0, "predict_s": 2.0, "load_1min": 0.5},
            {"n_drives": 8, "wall_s": 90.0, "per_drive_s": 11.25, "marginal_s": 10.0, "cpu_s": 170.0,
             "surface_fit_s": 2.5, "surfaces_s": 0.5, "predict_s": 9.0, "load_1min": 1.5}]
    rows[1]["marginal_cpu_s"] = 20.0
    text = bench_scale.table(rows, cores=2)
    assert "| 8 | 90.0 | 11.25 | 10.00 | 170.0 | 21.25 | 20.00 | 12.0 | 1.5 |" in text
    assert "| 1 | 20.0 | 20.00 |  | 30.0 | 30.00 |  | 3.0 | 0.5 |" in text


def test_projection_extends_the_cpu_of_the_two_largest_runs():
    rows = [{"n_drives": n, "cpu_s": c} for n, c in ((1, 45.0), (8, 280.0), (32, 1000.0))]
    p = bench_scale.projection(rows, 100, cores=2)
    assert p["from_n"] == [8, 32] and p["cpu_per_added_drive_s"] == 30.0
    assert p["cpu_s"] == 1000.0 + 30.0 * 68 and p["min_wall_s"] == p["cpu_s"] / 2
    assert bench_scale.projection(rows, 32, cores=2) is None, "measured: nothing to project"
    assert bench_scale.projection(rows[:1], 100, cores=2) is None, "one run gives no growth"


def test_record_round_trip_and_docs_table(tmp_path):
    import pytest

    from pipeline.docs import scale_runs
    from pipeline.errors import PipelineError

    rows = [{"kind": "examples", "label": "four drives", "n_drives": 4, "wall_s": 100.0, "cpu_s": 80.0, "others_cpu_s": 20.0,
             "load_1min": 1.5}]
    bench_scale.write_record(rows, tmp_path / "2026-01-01.jsonl", commit="abc1234", machine="2 cores",
                             day="2026-01-01", note="a note")
    [(head, got)] = bench_scale.read_records(tmp_path)
    assert head["commit"] == "abc1234" and got == rows
    table = scale_runs(tmp_path)
    assert "| four drives | `abc1234` | 4 | 100 | 25 | 80 | 20 | 20 | 1.5 |" in table
    with pytest.raises(PipelineError, match="'kind'"):     # a row must say what it measures
        bench_scale.write_record([{k: v for k, v in rows[0].items() if k != "kind"}], tmp_path / "x.jsonl",
                                 commit="c", machine="m", day="2026-01-01")
    assert not (tmp_path / "x.jsonl").exists()
    head_line = (tmp_path / "2026-01-01.jsonl").read_text().splitlines()[0]
    (tmp_path / "2026-01-02.jsonl").write_text(head_line + '\n{"label": "four drives", "n_drives": 4}\n')
    with pytest.raises(PipelineError, match="line 2: key 'kind'"):
        bench_scale.read_records(tmp_path)
    (tmp_path / "2026-01-02.jsonl").write_text('{"record": "make bench"}\n')
    with pytest.raises(PipelineError, match="header"):
        bench_scale.read_records(tmp_path)
