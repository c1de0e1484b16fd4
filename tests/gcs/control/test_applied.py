"""Which command was applied: from the echo's torques, from a later echo's age and the
packet sent, held from the sample before; a guess with a spread otherwise."""

from __future__ import annotations

import numpy as np

from gcs.control.applied import AppliedRecord

ROWS = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]])


def test_the_echoes_own_torques_come_first() -> None:
    r = AppliedRecord(2)
    r.on_command(10, ROWS)
    r.on_echo(11, 1, np.array([9.0, 9.0]))
    got = r.applied(11)
    assert got.known and np.array_equal(got.u, [9.0, 9.0])


def test_an_age_reads_the_row_of_the_packet_sent() -> None:
    r = AppliedRecord(2)
    r.on_command(10, ROWS)
    r.on_echo(12, 2, None)
    got = r.applied(12)
    assert got.known and np.array_equal(got.u, ROWS[2])


def test_a_hold_is_the_sample_before() -> None:
    r = AppliedRecord(2)
    r.on_command(10, ROWS)
    r.on_echo(10, 0, None)
    r.on_echo(11, None, None)
    r.on_echo(12, None, None)
    got = r.applied(12)
    assert got.known and np.array_equal(got.u, ROWS[0])


def test_what_no_echo_told_is_a_guess_with_a_spread() -> None:
    r = AppliedRecord(2)
    r.on_command(20, ROWS)
    r.on_command(19, ROWS + 1.0)
    got = r.applied(20)
    assert not got.known
    assert np.array_equal(got.u, ROWS[0])  # the packet stamped for the sample, age 0
    assert np.all(got.spread > 0.4)  # the other candidate differs by 1.3 in each input
    nothing = AppliedRecord(2).applied(5)
    assert not nothing.known and np.array_equal(nothing.u, [0.0, 0.0])


def test_prune_forgets_old_samples() -> None:
    r = AppliedRecord(2)
    r.on_command(10, ROWS)
    r.on_echo(10, None, np.array([1.0, 1.0]))
    r.prune(11)
    assert not r.applied(10).known
