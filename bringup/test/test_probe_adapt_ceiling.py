"""bench/probe_adapt_ceiling.py on a few frames: the oracle labels the policy's frames, a C is
fitted to them (it fits its own training frames better than the shipped C does), both drive the
same test episodes, and the probe is a function of its seeds."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "probe_adapt_ceiling.py"


def _probe(out: Path) -> dict:
    subprocess.run([sys.executable, str(SCRIPT), "--steps", "20", "--fit-iters", "200",
                    "--test-episodes", "2", "--out", str(out)],
                   check=True, capture_output=True, timeout=300)
    return json.loads(out.read_text())


def test_the_probe_fits_c_to_the_oracle_and_drives_both(tmp_path):
    first = _probe(tmp_path / "a.json")
    assert first["frames"] == 20 * first["worlds"]
    assert abs(sum(first["oracle_action_shares"]) - 1) < 1e-9
    # 200 Adam steps on 128 frames: the fit beats the shipped C on the frames it was fitted to
    assert first["refitted_agreement_train"] > first["shipped_agreement_train"]
    n = len(first["test_seeds"]) * first["test_episodes_per_seed"]
    assert len(first["shipped"]) == len(first["refitted"]) == n
    lo, hi = first["paired_gain_ci"]
    assert lo <= first["paired_gain_mean"] <= hi
    assert _probe(tmp_path / "b.json") == first  # seeded worlds, oracle and fit
