"""The claims at a glance (selfd/report/claims_table.py): the deciding effect, what limits a
verdict, the table and claims.png."""
from __future__ import annotations

from selfd.report.claims import FAILS, HOLDS, NOT_RUN, UNRESOLVED, Claim, Effect, Verdict
from selfd.report.claims_table import claims_rows, effect_text, key_effect, limit, plot_claims


def _v(status, *effects, gates=()):
    return Verdict(status, "evidence", effects=tuple(effects), gates=gates)


A, B = Effect("nS-Singapore ADE", 0.12, 0.05, 0.19), Effect("Waymo ADE", 0.02, -0.03, 0.07)


def test_the_weakest_effect_decides_a_claim_over_several_targets():
    assert key_effect(_v(UNRESOLVED, A, B)) is B and key_effect(_v(HOLDS, A)) is A
    worse = Effect("Argoverse ADE", -0.15, -0.23, -0.07)
    assert key_effect(_v(FAILS, A, worse)) is worse
    below = [Effect("w", g, g - 0.02, g + 0.02, need="below +5%") for g in (-0.3, 0.01)]
    assert key_effect(_v(HOLDS, *below)) is below[1]  # no clear gain: the highest gain is the closest call
    assert effect_text(A) == "+12 % [+5, +19]" and effect_text(Effect("SR", 8.0, 0.0, 16.0, "points")) == "+8 pts [+0, +16]"


def test_what_limits_a_verdict_in_numbers():
    assert limit(_v(HOLDS, A)) == ""
    assert limit(_v(UNRESOLVED, B)) == "Waymo ADE: +2 % [-3, +7], ±5 points; about 6.2× the seeds × scenes to resolve it"
    assert limit(_v(UNRESOLVED, Effect("Waymo ADE", -0.002, -0.16, 0.10))).endswith(
        "an effect near 0 (over 100× the seeds × scenes to resolve it)")
    assert limit(_v(FAILS, Effect("nS-Boston ADE", 0.06, -0.01, 0.12, need="above +20%"))) == (
        "+6 % [-1, +12] on nS-Boston ADE; the claim needs above +20%")
    gate = _v(FAILS, Effect("nS-Boston ADE", 0.06, -0.01, 0.12, need="above +20%"))
    assert limit(_v(UNRESOLVED, A, gates=(("Image gate", gate),))) == (
        "Image gate does not hold: +6 % [-1, +12] on nS-Boston ADE, needs above +20%")


def test_claims_table_and_figure(tmp_path):
    c1 = Claim("pseudo_labeling", "SelfD beats the baseline", None)
    c2 = Claim("pseudo_labeling", "Image use", None, control=True)
    verdicts = [(c1, "laptop, synthetic world 0", _v(HOLDS, A)), (c1, "laptop, synthetic world 1", _v(HOLDS, A)),
                (c2, "laptop, synthetic world 0", _v(UNRESOLVED, B))]
    grid, groups = claims_rows(verdicts, {c1: _v(HOLDS, Effect("x", 0.2, 0.2, 0.2))}, {"pseudo_labeling": "Table 2"})
    assert groups == ["laptop, synthetic world 0", "laptop, synthetic world 1"]
    assert grid.iloc[0].tolist() == ["Table 2", "SelfD beats the baseline", "**holds** +12 % [+5, +19]",
                                     "**holds** +12 % [+5, +19]", "+20 %", "yes", ""]
    assert grid.iloc[1]["claim"].endswith("*(ours: a control)*") and grid.iloc[1].iloc[3] == "–"
    c3 = Claim("pseudo_labeling", "SelfD lowers the error", None)
    room = {("pseudo_labeling", "laptop, synthetic world 0"): "headroom to oracle_target (ADE): Waymo -20 %"}
    grid, _ = claims_rows([(c3, "laptop, synthetic world 0", _v(UNRESOLVED, B)), (c2, "laptop, synthetic world 0",
                                                                                  _v(UNRESOLVED, B))], {}, {}, room)
    assert grid.iloc[0]["what limits it"].endswith("; headroom to oracle_target (ADE): Waymo -20 %")
    assert "headroom" not in grid.iloc[1]["what limits it"]  # a control's limit is its own
    path = plot_claims(verdicts, {}, {"pseudo_labeling": "Table 2"}, tmp_path / "claims.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    nothing = [(c1, "g", Verdict(UNRESOLVED, "e"))]
    assert plot_claims(nothing, {}, {}, tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()


def test_what_limits_a_claim_is_read_where_it_ran_not_in_a_pooled_group_not_run():
    c = Claim("hours", "More video helps", None)
    verdicts = [(c, "laptop, synthetic world 0", _v(UNRESOLVED, B)),
                (c, "laptop, synthetic world 1", Verdict(NOT_RUN, "missing runs")),
                (c, "laptop, synthetic pooled", Verdict(NOT_RUN, "missing runs"))]
    grid, _ = claims_rows(verdicts, {}, {})
    assert grid.iloc[0]["what limits it"].startswith("Waymo ADE: +2 % [-3, +7]")
    ran = verdicts[:2] + [(c, "laptop, synthetic pooled", _v(UNRESOLVED, A))]
    assert claims_rows(ran, {}, {})[0].iloc[0]["what limits it"].startswith("nS-Singapore ADE")
