"""A run's report (``gcs report``): figures and a summary, from the run's MCAP logs.

:mod:`gcs.report.run` reads the logs into a :class:`~gcs.report.run.Run`,
:mod:`gcs.report.stats` computes its numbers, :mod:`gcs.report.summary` writes them as
Markdown, :mod:`gcs.report.figures` draws them (matplotlib, the ``report`` extra) and
:func:`gcs.report.make.make_report` writes it all to a directory:

==================  ======================================================================
file                what it shows
==================  ======================================================================
``network.png``     per link, the delay of every packet (samples) over time and the
                    packets lost, with the loss rate over a sliding window (Figs. 3, 4)
``delay_modes.png`` the delay-mode (Markov chain) evolution of each link over a window of
                    the run, S/C delay and C/A command age (Fig. 5)
``tracking.png``    reference, measured camera angle (faults included), estimated and (with
                    the vehicle log) true camera angle, and the tracking error (Figs. 6-8)
``states.png``      the four plant states: estimate, and truth from the vehicle log (Fig. 9)
``supervisor.png``  the supervisor's state over time
``compare.png``     with runs to compare: the tracking of each run on one plot (e.g. ours
                    against ``--controller conventional``, with and without faults)
``summary.md``      tracking errors, link delays and losses, time in each supervisor state,
                    loop timing, and the compared runs
==================  ======================================================================

With several vehicles in one log the figures of vehicle ``vN`` (N > 1) are prefixed ``vN-``.
"""
