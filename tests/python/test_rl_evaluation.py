"""Evaluation summaries: the Wilson interval against published values, groups per branch and per
arch type."""

import json

import pytest

from endoarch.rl.evaluation import arch_type_of, summarize, wilson_interval


@pytest.mark.parametrize("k, n, lo, hi", [
    (75, 100, 0.6570, 0.8245),   # the textbook example: 75/100 -> [65.7%, 82.5%]
    (0, 10, 0.0, 0.2775),        # no success: the upper bound z^2 / (n + z^2)
    (10, 10, 0.7225, 1.0),
    (1, 2, 0.0945, 0.9055),
])
def test_wilson_interval(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=5e-4) and b == pytest.approx(hi, abs=5e-4)


def test_wilson_interval_narrows_with_n():
    widths = [wilson_interval(n // 2, n)[1] - wilson_interval(n // 2, n)[0] for n in (10, 100, 1000)]
    assert widths[0] > widths[1] > widths[2] and widths[2] < 0.07


def _record(i, success, geometry_id, branch):
    return {"success": success, "return": 0.0, "steps": 10, "average_translation_speed": 10.0 + i,
            "trajectory_length": 100.0, "path_ratio": 0.5, "max_contact_force": 1.0,
            "mean_contact_force": 0.1, "geometry_id": geometry_id, "target_branch": branch, "sim_error": None}


def test_summary_groups_per_branch_and_arch_type():
    recs = [_record(0, True, "I-s1-w1-h1-d0.75", "lsa"), _record(1, False, "I-s2-w1-h1-d0.75", "lcca"),
            _record(2, True, "VII-s3-w1.2-h0.8-d0.75", "lsa"), _record(3, True, "Vb-s4-w1-h1-d0.75", "bct")]
    s = summarize(recs)
    assert s["success"] == 0.75 and s["episodes"] == 4
    assert s["success_ci95"] == pytest.approx(list(wilson_interval(3, 4)))
    assert {k: v["episodes"] for k, v in s["per_arch_type"].items()} == {"I": 2, "VII": 1, "Vb": 1}
    assert s["per_arch_type"]["I"]["success"] == 0.5
    assert s["per_branch"]["lsa"]["success"] == 1.0 and s["per_branch"]["lcca"]["success"] == 0.0
    assert arch_type_of("custom-0123abcd") == "custom"


def test_forward_controller_pushes_straight():
    from endoarch.rl.evaluation import ForwardController
    c = ForwardController()
    c.reset()
    a = c.act(None)
    assert a.dtype.name == "float32" and a.tolist() == [1.0, 0.0]


def test_background_evaluation_equals_the_inline_one():
    """The same policy weights on the same fixed episodes: the evaluation process reports exactly
    what evaluate() in this process does (episodes are deterministic)."""
    import torch

    from endoarch.rl import preset
    from endoarch.rl.evaluation import BackgroundEvaluator, evaluate
    from endoarch.rl.collect import env_spaces
    from endoarch.rl.sac import ActorModel, Policy

    cfg = preset("quick")
    torch.manual_seed(3)
    actor = ActorModel(cfg, *env_spaces(cfg.eval_env_kwargs()))
    weights = {k: v.detach().numpy().copy() for k, v in actor.state_dict().items()}
    kw = dict(cfg.eval_env_kwargs(), max_episode_steps=25)
    inline, _ = evaluate(lambda env: Policy(actor, deterministic=True), kw, 3, eval_seed=77)
    bg = BackgroundEvaluator(cfg, kw, 3, eval_seed=77)
    try:
        assert bg.submit({"env_steps": 5}, weights) and not bg.submit({"env_steps": 6}, weights)
        done = None
        for _ in range(240):
            done = bg.poll(timeout=1.0)
            if done is not None:
                break
        assert done is not None, "no result within 4 minutes"
        meta, got_weights, summary = done
        assert meta == {"env_steps": 5} and not bg.busy
        assert json.dumps(summary, sort_keys=True) == json.dumps(inline, sort_keys=True)  # NaN-safe
    finally:
        bg.close()
    assert not bg.proc.is_alive()
