"""Early-termination probe (issue 16 part 1, docs/EARLY_TERMINATION.md): could the firmware stop
summing a model's dimensions early, and what would it save?

For each checkpoint (a trained NavHD; an envelope model is folded into the plain one first,
`NavHD.folded`), on 4,000 held-out simulator frames of its own driving and 4,000 calibration
frames of another seed (both as `navhd export` draws them), in float and in the fixed-point
reference (`navhd.export.fixed_point`, the exporter's quantization, blob order):

- the scores known after m dimensions, P_m = the full score minus the later dimensions'
  variable part (float: C_j sin(2 B_j s + b_j) / 2; fixed: Cq_j SIN_Q14(phase_j); the constant
  sin(b) part is folded in K), at checkpoints m = 32, 64, ..., 224;
- exact rule: stop at m when the leader L of P_m beats every b by more than
  peak * sum_{j >= m} |C_Lj - C_bj| (peak: 1/2 in float, SIN_PEAK in fixed): what the later
  dimensions can move, so the action is the full sum's, always;
- statistical rule: the full score estimated as (1 + alpha_m) P_m + mu_m (a least-squares
  scalar and a per-action mean, fitted on the calibration frames), its per-pair residual sd
  sigma_m(a, b); stop when every estimated margin of L exceeds z sigma_m(L, b), z the smallest
  of a grid whose agreement with the full argmax on the calibration frames is >= 99.5%;
  agreement and dimensions are then measured on the held-out frames. Both rules are a
  per-checkpoint threshold table on the firmware's P_m differences (for the statistical one,
  (z sigma - mu_L + mu_b) / (1 + alpha_m)).
  (`held_out_z`: z chosen on the held-out frames themselves, the optimistic reference.)
- instructions: 211 + 19.75 per dimension summed (infer_m4.S: 15.75 encoder + 4 similarity per
  dimension; 5,267 - 256 x 19.75 = 211 fixed) + 210 per checkpoint evaluated (the previous
  attempt's measured cost, firmware/README.md at 9503744), for all seven checkpoints and for
  the cheapest subset of at most 4, none included (chosen on the calibration frames, measured
  on the held-out ones).
- the same for C rounded to nearest (`fixed_nearest`) instead of with the exporter's error
  feedback;
- with --drive: `navhd eval --episodes 50 --seed 123` in nominal and field, in-process;
- with --export: what `navhd export --early-exit stat` and `--early-exit exact` (default
  checkpoints) fit, in-process (`export_checkpoint`, navhd.export.early_exit): the firmware's own
  plan, stricter than the estimate above (at most the checkpoints whose worst case stays within
  +3% of the full path, which its unicorn cost model allows one of; z set at 99.8% on the
  calibration frames; per-rule quantization); its held-out agreement, dimensions and
  instructions by that cost model.

Run: nice -n 19 .venv/bin/python bench/probe_early_exit.py LABEL=DIR/model.pt ... [--drive]
Writes (merges by label into) bench/results/early_exit.json; `--table` prints it as markdown.
"""
from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch

from navhd.export import fixed_point as fp
from navhd.export.exporter import agreement, max_ranges_from_layout, navhd_parameters

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results" / "early_exit.json"
CHECKPOINTS = (32, 64, 96, 128, 160, 192, 224)
FRAMES = 4000
SEED = 0  # held-out frames; calibration frames use SEED + 7919, as `navhd export` does
TARGET_AGREEMENT = 0.995
FULL_INSTRUCTIONS = 5267  # navhd_infer, unicorn (firmware/README.md)
PER_DIM = 15.75 + 4.0  # infer_m4.S: encoder + similarity per dimension
FIXED = FULL_INSTRUCTIONS - 256 * PER_DIM  # 211
PER_CHECKPOINT = 210.0  # the previous attempt's measured checkpoint cost
INSTRUCTION_TARGET = 2630
Z_GRID = np.concatenate([np.arange(0.0, 3.0, 0.02), np.arange(3.0, 40.0, 0.1)])


class Terms:
    """A model's scores as Q = V @ C.T + q0, V the per-dimension variable part, |V| <= peak.

    Shapes: V [N, n], C [k, n], q0 [k].
    """

    def __init__(self, V: np.ndarray, C: np.ndarray, q0: np.ndarray, peak: float) -> None:
        self.V, self.C, self.q0, self.peak = V, C, q0, peak
        self.points = tuple(m for m in CHECKPOINTS if m < C.shape[1])  # the checkpoints

    def prefix(self, m: int) -> np.ndarray:
        return self.V[:, :m] @ self.C[:, :m].T + self.q0

    def full(self) -> np.ndarray:
        return self.prefix(self.C.shape[1])

    def tail_bound(self, m: int) -> np.ndarray:
        """[k, k]: peak * sum_{j >= m} |C_aj - C_bj|."""
        tail = self.C[:, m:]
        return self.peak * np.abs(tail[:, None, :] - tail[None, :, :]).sum(axis=2)


def float_terms(B: np.ndarray, b: np.ndarray, C: np.ndarray, obs: np.ndarray) -> Terms:
    """C centred over actions, as the firmware's (the argmax is the same; the part common to
    every action, the state's value, would only blur the statistical rule's fit)."""
    S = np.sin(2.0 * obs @ B.T + b)
    C = C - C.mean(axis=0, keepdims=True)
    return Terms(0.5 * S, C, C @ (-0.5 * np.sin(b)), 0.5)


def fixed_terms(model: fp.FixedPointNavHD, s_q15: np.ndarray) -> Terms:
    s = s_q15.astype(np.int64)
    acc = (s @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF
    phase = ((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF
    k_full = np.concatenate([-model.k_q.astype(np.int64), [int(model.k_q.astype(np.int64).sum())]])
    return Terms(fp.sin_q14(phase), model.full_c(), k_full, float(fp.SIN_PEAK))


def lead_margins(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(leader [N], margin of the leader over each action [N, k], +inf on the leader itself)."""
    lead = np.argmax(P, axis=1)
    margin = P[np.arange(len(P)), lead][:, None] - P
    margin[np.arange(len(P)), lead] = np.inf
    return lead, margin


def exact_stops(t: Terms) -> tuple[np.ndarray, np.ndarray]:
    """(stop [c, N] bool, leader [c, N]) of the exact rule at each checkpoint."""
    stops, leads = [], []
    for m in t.points:
        lead, margin = lead_margins(t.prefix(m).astype(np.float64))
        bound = t.tail_bound(m).astype(np.float64)[lead]  # [N, k]: the leader's row
        stops.append(np.all(margin > bound, axis=1))
        leads.append(lead)
    return np.array(stops), np.array(leads)


class StatRule:
    """The statistical rule's per-checkpoint estimate, fitted on calibration frames."""

    def __init__(self, t: Terms) -> None:
        full = t.full().astype(np.float64)
        self.fits = []
        for m in t.points:
            P = t.prefix(m).astype(np.float64)
            Pc, tail = P - P.mean(axis=0), full - P
            tail_c = tail - tail.mean(axis=0)
            alpha = float(np.vdot(Pc, tail_c) / max(np.vdot(Pc, Pc), 1e-30))
            alpha = max(alpha, -0.9)  # keep 1 + alpha > 0 (the firmware divides by it)
            mu = (tail - alpha * P).mean(axis=0)
            est = (1 + alpha) * P + mu
            resid = full - est
            diff = resid[:, :, None] - resid[:, None, :]
            sigma = np.sqrt(np.mean(diff**2, axis=0)) + 1e-12  # [k, k]
            self.fits.append((alpha, mu, sigma))

    def ratios(self, t: Terms) -> tuple[np.ndarray, np.ndarray]:
        """(ratio [c, N]: the least estimated margin of the leader in sigmas, leader [c, N])."""
        out, leads = [], []
        for m, (alpha, mu, sigma) in zip(t.points, self.fits, strict=True):
            est = (1 + alpha) * t.prefix(m).astype(np.float64) + mu
            lead, margin = lead_margins(est)
            out.append(np.min(margin / sigma[lead], axis=1))
            leads.append(lead)
        return np.array(out), np.array(leads)


def run_rule(stop: np.ndarray, lead: np.ndarray, full_action: np.ndarray, n: int,
             subset: tuple[int, ...], points: tuple[int, ...]) -> dict:
    """First stop among the checkpoints in `subset` (indices): agreement, dims, instructions."""
    frames = stop.shape[1]
    dims = np.full(frames, n, dtype=np.int64)
    action = full_action.copy()
    evaluated = np.zeros(frames, dtype=np.int64)
    open_ = np.ones(frames, dtype=bool)
    for i in subset:
        evaluated += open_
        now = open_ & stop[i]
        dims[now], action[now] = points[i], lead[i][now]
        open_ &= ~now
    instr = FIXED + PER_DIM * dims + PER_CHECKPOINT * evaluated
    return {"checkpoints": [points[i] for i in subset],
            "agreement": float(np.mean(action == full_action)),
            "dims_mean": float(dims.mean()), "instructions_mean": float(instr.mean()),
            "instructions_max": float(FIXED + PER_DIM * n + PER_CHECKPOINT * len(subset)),
            "stops": {str(points[i]): float(np.mean(dims == points[i]))
                      for i in subset} | {str(n): float(np.mean(dims == n))}}


def stat_at(ratio: np.ndarray, lead: np.ndarray, full_action: np.ndarray, n: int,
            subset: tuple[int, ...], points: tuple[int, ...]) -> tuple[float, dict]:
    """The smallest z of Z_GRID at which the rule agrees on >= TARGET_AGREEMENT of frames."""
    for z in Z_GRID:
        r = run_rule(ratio > z, lead, full_action, n, subset, points)
        if r["agreement"] >= TARGET_AGREEMENT:
            return float(z), r
    return float("inf"), run_rule(ratio > np.inf, lead, full_action, n, subset, points)


def measure(calib: Terms, held: Terms) -> dict:
    n = held.C.shape[1]
    full_c = np.argmax(calib.full(), axis=1)
    full_h = np.argmax(held.full(), axis=1)
    points = held.points
    every = tuple(range(len(points)))
    # up to 4 checkpoints; none at all (the full path) is one of the choices
    subsets = [s for r in range(5) for s in itertools.combinations(every, r)]
    out: dict = {"prefix_argmax_agreement": {
        str(m): float(np.mean(np.argmax(held.prefix(m), axis=1) == full_h)) for m in points}}
    # exact
    stop_c, lead_c = exact_stops(calib)
    stop_h, lead_h = exact_stops(held)
    alone = {str(m): float(stop_h[i].mean()) for i, m in enumerate(points)}
    every_h = run_rule(stop_h, lead_h, full_h, n, every, points)
    assert every_h["agreement"] == 1.0, "the exact rule disagreed with the full sum"
    best = min(subsets, key=lambda s: run_rule(stop_c, lead_c, full_c, n, s,
                                               points)["instructions_mean"])
    bound = held.tail_bound(points[0])
    out["exact"] = {"stops_alone": alone, "all_checkpoints": every_h,
                    "best_subset": run_rule(stop_h, lead_h, full_h, n, best, points),
                    "tail_bound_over_median_margin": {
                        str(m): float(held.tail_bound(m).max() / max(_median_margin(held), 1e-30))
                        for m in points},
                    "full_bound": float(bound.max())}
    # statistical
    rule = StatRule(calib)
    ratio_c, slead_c = rule.ratios(calib)
    ratio_h, slead_h = rule.ratios(held)
    z_all, _ = stat_at(ratio_c, slead_c, full_c, n, every, points)
    best_s, best_z, best_cost = every, z_all, np.inf
    for s in subsets:
        z, r = stat_at(ratio_c, slead_c, full_c, n, s, points)
        if r["instructions_mean"] < best_cost:
            best_s, best_z, best_cost = s, z, r["instructions_mean"]
    out["stat"] = {
        "target_agreement": TARGET_AGREEMENT,
        "stops_alone_at_z": {str(m): float((ratio_h[i] > z_all).mean())
                             for i, m in enumerate(points)},
        "all_checkpoints": {
            "z": z_all, **run_rule(ratio_h > z_all, slead_h, full_h, n, every, points)},
        "best_subset": {
            "z": best_z, **run_rule(ratio_h > best_z, slead_h, full_h, n, best_s, points)},
        "alpha": [fit[0] for fit in rule.fits],
    }
    # z chosen on the held-out frames themselves: the saving at exactly >= 99.5% there (an
    # optimistic reference; the calibrated z above is what an export could use)
    for key, s in (("all_checkpoints", every), ("best_subset", best_s)):
        z, r = stat_at(ratio_h, slead_h, full_h, n, s, points)
        out["stat"][key]["held_out_z"] = {"z": z, **r}
    out["median_margin"] = _median_margin(held)
    return out


def _median_margin(t: Terms) -> float:
    top2 = np.sort(t.full().astype(np.float64), axis=1)[:, -2:]
    return float(np.median(top2[:, 1] - top2[:, 0]))


def drive(path: Path) -> dict:
    """`navhd eval --model path --episodes 50 --seed 123 [--profile field]`, in-process."""
    from navhd_bringup.cli.envs import SIM, make_vector_env, sim_layout_from

    from navhd.learn.evaluate import evaluate
    from navhd.policy import Policy

    out = {}
    for profile in ("nominal", "field"):
        policy = Policy.from_checkpoint(path)
        env = make_vector_env(50, 123, env=SIM, profile=profile,
                              layout=sim_layout_from(policy, SIM))
        stats = evaluate(lambda obs, p=policy: p.act(obs)[0], env, 50, seed=123,
                         history=policy.history)
        env.close()
        out[profile] = stats
    return out


def export_plans(path: Path, frames: int = FRAMES, seed: int = SEED) -> dict:
    """`navhd export --model path --early-exit RULE [--observations frames --seed seed]` for both
    rules, in-process: the fitted plan (checkpoints, z, calibration and held-out figures) of the
    report, per rule, and the blob's fixed-point agreement with float."""
    import tempfile

    from navhd_sim.rollouts import simulated_ranges

    from navhd.export.exporter import export_checkpoint

    out = {}
    for rule in ("stat", "exact"):
        with tempfile.TemporaryDirectory() as tmp:
            report = export_checkpoint(path, tmp, frames=simulated_ranges, observations=frames,
                                       seed=seed, early_exit=rule)
        plan = dict(report.early_exit[rule])
        plan["fixed_vs_float_agreement"] = report.agreement
        out[rule] = plan
    return out


def probe(path: Path, frames: int, seed: int) -> dict:
    from navhd_sim.rollouts import simulated_ranges

    from navhd.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    model = ckpt.build_model().eval()
    plain = model.folded() if hasattr(model, "folded") else model
    B, b, C = navhd_parameters(plain)
    max_range = max_ranges_from_layout(ckpt.layout, B.shape[1])
    calib = simulated_ranges(plain, ckpt.layout, frames, seed + 7919)
    held = simulated_ranges(plain, ckpt.layout, frames, seed)
    probe_q = fp.quantize_navhd(B, b, C, max_range)
    fixed = fp.quantize_navhd(B, b, C, max_range,
                              calibration_q15=fp.observe_q15(calib, probe_q))
    agree = agreement(plain, fixed, held, max_range)
    from navhd.layout import normalize

    def obs(r: np.ndarray) -> np.ndarray:
        return np.nan_to_num(normalize(r, max_range), nan=0.0).astype(np.float32).astype(float)

    ft_c, ft_h = float_terms(B, b, C, obs(calib)), float_terms(B, b, C, obs(held))
    with torch.no_grad():
        torch_q = plain(torch.from_numpy(obs(held)).float()).double().numpy()
    torch_q -= torch_q.mean(axis=1, keepdims=True)
    assert np.allclose(ft_h.full(), torch_q, atol=1e-3), "float terms do not match the model"
    xt_c = fixed_terms(fixed, fp.observe_q15(calib, fixed))
    xt_h = fixed_terms(fixed, fp.observe_q15(held, fixed))
    # C rounded to nearest instead of with error feedback (which lets later dimensions make up
    # for the earlier ones' rounding: good for the full sum, bad for its prefixes)
    nearest = fp.quantize_navhd(B, b, C, max_range)
    nt_c = fixed_terms(nearest, fp.observe_q15(calib, nearest))
    nt_h = fixed_terms(nearest, fp.observe_q15(held, nearest))
    scores, _ = fp.infer(fixed, fp.observe_q15(held, fixed))
    assert np.array_equal(xt_h.full(), scores.astype(np.int64)), "fixed terms != fp.infer"
    # how much of the trained order the blob keeps in its first fine_start dimensions
    blob_rows = {row.tobytes(): i for i, row in enumerate(fixed.b_q)}
    b_q = np.clip(np.rint(B / np.pi * 2.0 ** (17 - fixed.shift)), -32768, 32767)
    order = np.array([blob_rows.get(r.astype(np.int16).tobytes(), -1) for r in b_q])
    return {
        "checkpoint": str(path), "hyper": dict(model.hyper), "frames": frames, "seed": seed,
        "fixed_vs_float_agreement": agree[0], "fine_start": fixed.fine_start,
        "blob_keeps_trained_order": bool(np.all(order == np.arange(len(order)))),
        "first_fine_start_dims_in_place": float(np.mean(order[:fixed.fine_start]
                                                       < fixed.fine_start)),
        "full_path_instructions": FIXED + PER_DIM * fixed.n,
        "float": measure(ft_c, ft_h), "fixed": measure(xt_c, xt_h),
        "fixed_nearest": {"fixed_vs_float_agreement": agreement(plain, nearest, held,
                                                                max_range)[0],
                          **measure(nt_c, nt_h)},
    }


def table(results: dict) -> str:
    """The markdown table of docs/EARLY_TERMINATION.md, from the results file (fixed point)."""
    rows = ["| variant | seed | nominal m | field m | fixed = float | exact: mean dims (all) "
            "| exact: est. instr (best subset) | stat: mean dims (all) | stat: est. instr "
            "(best subset) | stat agreement (held-out) | stat, z set on held-out: mean dims "
            "(all) / est. instr (best subset) | export stat: est. instr (checkpoints, "
            "agreement) | export exact: est. instr (checkpoints, agreement) |",
            "|" + "---|" * 13]
    for label in sorted(results, key=lambda name: (name != "shipped", name)):
        r = results[label]
        variant, _, seed = label.rpartition("-s")
        e, s = r["fixed"]["exact"], r["fixed"]["stat"]
        best = s["best_subset"]
        drive_m = r.get("drive", {})
        rows.append(
            f"| {variant or label} | {seed if variant else '-'} "
            f"| {drive_m.get('nominal', {}).get('distance_mean', float('nan')):.2f} "
            f"| {drive_m.get('field', {}).get('distance_mean', float('nan')):.2f} "
            f"| {100 * r['fixed_vs_float_agreement']:.2f}% "
            f"| {e['all_checkpoints']['dims_mean']:.1f} "
            f"| {e['best_subset']['instructions_mean']:,.0f} ({_points(e['best_subset'])}) "
            f"| {s['all_checkpoints']['dims_mean']:.1f} "
            f"| {best['instructions_mean']:,.0f} ({_points(best)}, z {best['z']:.2f}) "
            f"| {100 * best['agreement']:.2f}% "
            f"| {_held(s['all_checkpoints'], 'dims_mean', '.1f')} / "
            f"{_held(best, 'instructions_mean', ',.0f')} "
            f"| {_export(r, 'stat')} | {_export(r, 'exact')} |")
    return "\n".join(rows)


def _export(r: dict, rule: str) -> str:
    """The exporter's plan as 'est. instructions (checkpoints, agreement)', held-out frames."""
    plan = r.get("export", {}).get(rule)
    if plan is None:
        return "-"
    held = plan["held_out"]
    points = "/".join(str(m) for m in plan["checkpoints"]) or "none"
    return f"{held['instructions_est_mean']:,.0f} ({points}, {100 * held['agreement']:.2f}%)"


def _held(rule: dict, key: str, spec: str) -> str:
    held = rule.get("held_out_z")
    return format(held[key], spec) if held else "-"


def _points(rule: dict) -> str:
    return "/".join(str(m) for m in rule["checkpoints"]) or "none"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", metavar="LABEL=PATH")
    parser.add_argument("--frames", type=int, default=FRAMES)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--drive", action="store_true", help="also the 50-episode evals")
    parser.add_argument("--export", action="store_true",
                        help="also the plans `navhd export --early-exit stat|exact` fits")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--table", action="store_true", help="print the results as markdown")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    for item in args.models:
        label, path = item.split("=", 1)
        t0 = time.perf_counter()
        entry = probe(Path(path), args.frames, args.seed)
        if args.drive:
            entry["drive"] = drive(Path(path))
        elif results.get(label, {}).get("checkpoint") == entry["checkpoint"] and (
                "drive" in results[label]):  # probed again: the evals stand
            entry["drive"] = results[label]["drive"]
        if args.export:
            entry["export"] = export_plans(Path(path), args.frames, args.seed)
        elif results.get(label, {}).get("checkpoint") == entry["checkpoint"] and (
                "export" in results[label]):
            entry["export"] = results[label]["export"]
        entry["date"] = time.strftime("%Y-%m-%d")
        results[label] = entry
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
        fx = entry["fixed"]
        print(f"{label}: {time.perf_counter() - t0:.0f} s; fixed exact "
              f"{fx['exact']['all_checkpoints']['dims_mean']:.1f} dims "
              f"({fx['exact']['best_subset']['instructions_mean']:.0f} instr best); stat "
              f"{fx['stat']['all_checkpoints']['dims_mean']:.1f} dims "
              f"({fx['stat']['best_subset']['instructions_mean']:.0f} instr best, agreement "
              f"{fx['stat']['best_subset']['agreement']:.4f})"
              + (f"; drive {entry['drive']['nominal'].get('distance_mean')} / "
                 f"{entry['drive']['field'].get('distance_mean')}" if args.drive else "")
              + (f"; export stat {_export(entry, 'stat')}, exact {_export(entry, 'exact')}"
                 if args.export else ""),
              flush=True)
    if args.table:
        print(table(results))


if __name__ == "__main__":
    main()
