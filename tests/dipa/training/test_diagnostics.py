import pytest

from dipa.training.diagnostics import overconfidence_note


def history(nll: list[float], min_fde: list[float]) -> list[dict]:
    return [{"epoch": i + 1, "val": {"minFDE": f, "NLL": {"1.0": 0.0, "3.0": n}}} for i, (n, f) in
            enumerate(zip(nll, min_fde))]


@pytest.mark.parametrize("nll, min_fde, noted", [
    # a fine-tune at 1e-3 on 578 windows: NLL climbs 5.06 -> 9.11, minFDE within 1 %
    pytest.param([5.06, 5.79, 6.74, 8.11, 9.11], [1.306, 1.300, 1.302, 1.298, 1.295], True, id="climbing-nll-flat-fde"),
    # the same climb while minFDE still improves by 5 %: training is still learning the paths
    pytest.param([5.0, 5.5, 6.2], [1.30, 1.27, 1.235], False, id="fde-still-improving"),
    # rising every epoch, by 0.32 in all (at 3e-4): below the 0.5 that is noted
    pytest.param([4.62, 4.73, 4.93, 5.05], [1.270, 1.280, 1.285, 1.288], False, id="small-rise"),
    # a dip among the last three epochs
    pytest.param([5.0, 6.0, 5.9, 7.0], [1.3, 1.3, 1.3, 1.3], False, id="not-every-epoch"),
    pytest.param([5.0, 9.0], [1.3, 1.3], False, id="too-few-epochs"),
])
def test_overconfidence_is_noted_only_for_a_climbing_nll_at_a_flat_min_fde(nll, min_fde, noted):
    note = overconfidence_note(history(nll, min_fde))
    assert (note is not None) == noted
    if noted:
        assert note.startswith("note: validation NLL@3s rose") and f"{nll[-3]:.2f} to {nll[-1]:.2f}" in note
        assert "--lr" in note and "\n" not in note
