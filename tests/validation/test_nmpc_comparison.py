"""The NMPC comparison: the stiff corner start on the reduced plant, its table and figure."""

from __future__ import annotations

from stewart.params import load_params
from stewart.validation.nmpc_comparison import format_table, plot_comparison, run_comparison


def test_stiff_corner_start_is_stabilised_on_the_reduced_plant(tmp_path) -> None:
    """Fast plate rates with the ball far out: the damped step keeps the iterations sane,
    and the NMPC, which knows the transport term, lets the ball run out less than the MPC."""
    figures = run_comparison(load_params(), ["corner"], ("reduced",), progress=False)
    nmpc = figures["runs"][("corner", "reduced", "nmpc")]
    mpc = figures["runs"][("corner", "reduced", "mpc")]
    assert nmpc["fallbacks"] == 0
    assert nmpc["settling_s"] < 1.5
    assert nmpc["max_radius_m"] < mpc["max_radius_m"] - 0.005
    table = format_table(figures)
    assert "corner" in table and "nmpc" in table
    assert plot_comparison(figures, tmp_path / "n.png").stat().st_size > 10_000
