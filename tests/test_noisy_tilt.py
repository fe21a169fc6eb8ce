"""A load cell that turns noisy during a tilt (issue 14, item 2: "no load enters a weighing or a tilt analysis from
a channel that is faulted, overloaded or noisy in that window; a weighing repeats or the group is not assessed,
with the reason"): the tilt runs its course (a noisy channel's readings still mean something: no trip), it is not
kept, the event says why and what to do; a clean repeat is kept; without one the group is not assessed, with the
reason on the record. On the fake deck (the fault matrix covers the simulated one)."""

from __future__ import annotations

from model.recording import OperatorEntries
from station.sequencer import State
from tests.test_sequencer import FRONT, TRACTOR, TRAILER, AnalysisDouble, FakeDeck, make_inspection, to_ready

ENTRIES = OperatorEntries(tyres={"tractor_rear": "11R22.5"}, front_axle_capacity_kg=5400)


def _noisy_tractor_tilt(deck: FakeDeck, insp) -> None:  # type: ignore[no-untyped-def]
    insp.start("N1", "tractor-semitrailer", "op")
    to_ready(deck, insp, FRONT)
    insp.weigh()
    insp.next_group()
    to_ready(deck, insp, TRACTOR)
    insp.tilt()
    deck.step(60)
    deck.load_faults = ("noisy high_rear",)  # the indicator flags the channel noisy in mid-tilt
    deck.step(20)
    deck.load_faults = ()
    deck.step_until(lambda: insp.state is State.TILTED)
    assert not insp.monitor.trips  # noise does not stop the deck
    g = insp.group
    assert g is not None and g.tilt is None  # ... but the tilt is not kept
    assert g.attempts and g.attempts[-1]["used"] is False and "noisy high_rear" in g.attempts[-1]["reason"]
    texts = [e.text for e in insp.snapshot().events]
    assert any("tilt not kept" in t and "noisy high_rear" in t and "repeat the tilt" in t for t in texts), texts


def test_a_tilt_with_a_noisy_channel_is_not_kept_and_the_group_is_not_assessed_with_the_reason() -> None:
    deck = FakeDeck()
    analysis = AnalysisDouble()
    insp = make_inspection(deck, analyse=analysis)
    try:
        _noisy_tractor_tilt(deck, insp)
        insp.next_group()
        to_ready(deck, insp, TRAILER)
        insp.tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
        assert insp.group is not None and insp.group.tilt is not None  # the clean group is kept
        insp.next_group()
        insp.submit_entries(ENTRIES)
        assert insp.state is State.DONE
        assert str(insp.verdict).lower().replace("_", " ") == "not assessed", insp.verdict
        reasons = " ".join(insp.not_assessed)
        assert "tractor rear group not tilted" in reasons and "noisy high_rear" in reasons, reasons
        assert analysis.recordings == []  # nothing analysed from it
    finally:
        insp.close()


def test_a_clean_repeat_of_the_noisy_tilt_is_kept() -> None:
    deck = FakeDeck()
    insp = make_inspection(deck, analyse=AnalysisDouble())
    try:
        _noisy_tractor_tilt(deck, insp)
        insp.repeat_tilt()
        deck.step_until(lambda: insp.state is State.TILTED)
        g = insp.group
        assert g is not None and g.tilt is not None and g.attempts[-1]["used"] is True
        assert len(g.attempts) == 2
    finally:
        insp.close()
