"""The batched block of benchmarks.step_rate runs, reports every loop and states the goals."""

from __future__ import annotations

from benchmarks.batched_block import batched_markdown, batched_section, batched_variants
from benchmarks.step_rate import Settings, default_start_positions, run_interleaved


def test_batched_block_reports_ours_vmas_and_the_ratios() -> None:
    settings = Settings(quick=True, repeats=2, chunk_seconds=0.02, min_chunk=2, start_pool=2)
    variants = batched_variants(settings, default_start_positions(2))
    names = {v.name for v in variants}
    assert {"batched_B1", "batched_B32", "single", "vmas_B1", "vmas_B32"} <= names
    run_interleaved(variants, settings, log=lambda s: None)
    section = batched_section({v.name: v.result() for v in variants})
    assert [r["num_envs"] for r in section["rows"]] == [1, 32]
    for row in section["rows"]:
        assert row["error"] is None
        assert row["robot_steps_per_s"]["median"] > 0
        assert row["vmas_error"] is None  # vmas is in the lock: its loop must run
        assert row["ratio_to_vmas"]["median"] > 0
        assert row["ratio_to_single"]["median"] > 0
    text = batched_markdown(section)
    assert "| 32 |" in text and "VMAS" in text
