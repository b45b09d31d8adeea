"""Which open-loop family sets a factor, and what adding one family to a smaller set does."""

from drc_fmu.study import alternatives, analysis

LABEL = "corr-cycloidal T=0.70 crank=20"


def _record(family, label, condition, added, residual, t=None, peak=1e-4):
    method = {"family": family, "t_motion": t if t is not None else 0.7}
    r = {"id": f"{label}/{condition}", "condition": condition, "method": method, "family": family, "label": label,
         "error": None, "added_time": added, "peak_tau": 0.0, "peak_dq": 1e-4}
    for k in analysis.PEAK:
        r[k] = peak
    for k in analysis.RESIDUAL:
        r[k] = residual
    return r


def _records():
    rs = [_record("corr-cycloidal", LABEL, c, 0.1, 1e-8) for c in ("a", "b")]
    for c in ("a", "b"):
        # trapezoid: 100x the correction's residual; cycloidal: 2x under "a", 4x under "b"
        rs += [_record("trapezoid", f"trapezoid T={t}", c, added, 1e-6, t) for t, added in ((0.6, 0.0), (0.8, 0.2))]
        v = 2e-8 if c == "a" else 4e-8
        rs += [_record("cycloidal", f"cycloidal T={t}", c, added, v, t) for t, added in ((0.6, 0.0), (0.8, 0.2))]
    return rs


def test_ranking_puts_the_best_family_first_with_its_factor():
    rank = alternatives.ranking(_records(), LABEL, ("a", "b"))
    crank = rank[analysis.RESIDUAL[0]]
    assert [f for f, _, _ in crank["families"]] == ["cycloidal", "trapezoid"]
    assert abs(crank["families"][0][2] - 3.0) < 1e-12     # mean(2, 4) x 1e-8 / 1e-8
    assert abs(crank["families"][1][2] - 100.0) < 1e-9


def test_per_condition_names_the_winner_there():
    rows = alternatives.per_condition(_records(), LABEL, ("a", "b"), families=("trapezoid",), base=("trapezoid",))
    assert rows["a"]["crank"]["best"] == "cycloidal" and abs(rows["b"]["crank"]["best_value"] - 4e-8) < 1e-20
    assert abs(rows["a"]["crank"]["trapezoid"] - 1e-6) < 1e-18
    assert rows["b"]["follower"]["base_best"] == "trapezoid"


def test_family_effect_shows_what_one_added_family_costs():
    groups = {"model": ("a", "b")}
    effect = alternatives.family_effect(_records(), LABEL, groups, base=("trapezoid",))
    key = "model_residual_crank"
    assert abs(effect["base"][key] - 100.0) < 1e-9
    assert abs(effect["+cycloidal"][key] - 3.0) < 1e-12
    assert effect["all"][key] == effect["+cycloidal"][key]


def test_record_writes_json_and_tables(tmp_path):
    import json

    from drc_fmu.study import alternatives as alt

    run = tmp_path / "run"
    run.mkdir()
    recs = _records()
    (run / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    result = {"configuration": LABEL, "groups": {"model": {"per_condition": alt.per_condition(recs, LABEL, ("a",))}}}
    md = alt.markdown(result)
    assert "| a | model | 0.1 | 0.01 | cycloidal | 0.02 | n/a | n/a |" in md
