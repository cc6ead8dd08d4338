"""Ensemble.run's recorders (vibsand.sim.recorders): called after every launch window, they get the bits run returns."""
import numpy as np
import pytest

from vibsand.errors import InputError
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.recorders import ProgressRecorder, Recorder, StateRecorder, WindowRecorder
from vibsand.sim.solver import Effects, Ensemble


def _mk():
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=np.array([2.4, 2.6]), length=np.full(2, 20.0), ic_amp=np.full(2, 1.0),
                         noise=np.full(2, 0.01)))
    return Ensemble(pt, effects=Effects.oscillon(), n_cells=32, ic="oscillon")


def test_run_returns_what_its_window_recorder_holds_and_recorders_change_no_bit():
    win = WindowRecorder()
    a = _mk().run(7, periods_per_launch=3, snapshot_every=2, recorders=[win])
    b = _mk().run(7, periods_per_launch=3, snapshot_every=2)   # without recorders: the same bits
    assert a.obs.tobytes() == b.obs.tobytes() and a.snap_h.tobytes() == b.snap_h.tobytes()
    w = win.window()
    assert np.array_equal(w.periods, np.arange(7)) and w.obs.tobytes() == a.obs.tobytes()
    assert np.array_equal(w.snap_periods, [1, 3, 5]) and w.snap_v.tobytes() == a.snap_v.tobytes()
    assert np.array_equal(w.steps, a.steps) and [x.periods.size for x in win.windows] == [3, 3, 1]


def test_a_custom_recorder_sees_every_window_with_the_ensemble_at_its_end():
    class Ends(Recorder):
        def start(self, ensemble, periods):
            self.rows, self.periods, self.finished = [], periods, False

        def record(self, ensemble, window, done):
            self.rows.append((done, window.periods.copy(), ensemble.state()[0].copy(), window.steps.copy()))

        def finish(self, ensemble):
            self.finished = True

    r = Ends()
    e = _mk()
    a = e.run(7, periods_per_launch=3, recorders=[r])
    assert r.periods == 7 and r.finished
    assert [d for d, *_ in r.rows] == [3, 6, 7]
    assert [p.tolist() for _, p, _, _ in r.rows] == [[0, 1, 2], [3, 4, 5], [6]]
    assert np.array_equal(sum(s for *_, s in r.rows), a.steps)
    assert r.rows[-1][2].tobytes() == e.state()[0].tobytes()
    by_hand = _mk()                         # the state after the second window: as after advance(3) twice
    by_hand.advance(3)
    by_hand.advance(3)
    assert r.rows[1][2].tobytes() == by_hand.state()[0].tobytes()


def test_a_recorder_with_only_record_works_and_progress_is_called_first():
    calls = []

    class Bare:
        def record(self, ensemble, window, done):
            calls.append(("rec", done))

    _mk().run(5, periods_per_launch=2, progress=lambda d: calls.append(("progress", d)), recorders=[Bare()])
    assert calls == [("progress", 2), ("rec", 2), ("progress", 4), ("rec", 4), ("progress", 5), ("rec", 5)]


def test_state_recorder_keeps_the_states_at_the_chosen_periods():
    st = StateRecorder(at=[3, 7])
    a = _mk().run(7, periods_per_launch=3, recorders=[st, ProgressRecorder(lambda d: None)])
    assert [s[0] for s in st.states] == [3, 7]
    assert st.states[-1][3].tobytes() == a.obs[:, -1].tobytes()
    assert st.states[0][3].tobytes() == a.obs[:, 2].tobytes()


def test_an_object_without_record_is_refused_naming_recorders():
    with pytest.raises(InputError, match="recorders") as e:
        _mk().run(2, recorders=[object()])
    assert e.value.field == "recorders"
