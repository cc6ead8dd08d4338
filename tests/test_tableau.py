"""The time schemes as data: each registered tableau is consistent and meets its order conditions."""
import pytest

from vibsand.sim.tableau import TABLEAUS, Tableau, add_scheme


@pytest.mark.parametrize("order", sorted(TABLEAUS))
def test_each_registered_scheme_has_the_butcher_form_of_its_order(order):
    """The Shu-Osher weights give Butcher (A, b) with c the row sums of A and b meeting every order condition
    up to the scheme's order (made at registration; restated here with the known weights)."""
    t = TABLEAUS[order]
    A, b = t.butcher()
    assert t.order == order and t.source
    assert [sum(r) for r in A] == pytest.approx(list(t.c), abs=1e-15)
    want_b = {1: (1.0,), 2: (0.5, 0.5), 3: (1 / 6, 1 / 6, 2 / 3)}[order]
    assert b == pytest.approx(want_b, abs=1e-15)


def test_a_tableau_whose_stage_times_or_order_are_wrong_is_refused():
    """c must be A's row sums (Heun's weights with c = (0, 0.5)), and a claimed order must hold (Heun's weights
    claimed as third order fail b . c^2 = 1/3); a second scheme for a registered order is refused."""
    with pytest.raises(ValueError, match="row sums"):
        Tableau("bad c", 2, a=(0.0, 0.5), c=(0.0, 0.5))
    with pytest.raises(ValueError, match=r"b \. c\^2 = 1/3"):
        Tableau("Heun as third order", 3, a=(0.0, 0.5), c=(0.0, 1.0))
    with pytest.raises(ValueError, match="already has"):
        add_scheme(Tableau("another Euler", 1, a=(0.0,), c=(0.0,)))
    assert Tableau("Heun again", 2, a=(0.0, 0.5), c=(0.0, 1.0)).butcher()[1] == (0.5, 0.5)
