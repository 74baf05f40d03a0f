"""Rerun recordings of episodes and collected drives, and the viewer that opens them.

The only package that imports the rerun SDK: :mod:`lbw.record.streams` (what is
logged where), :mod:`lbw.record.blueprint` (the layout), :mod:`lbw.record.episode` (closed-loop
episodes), :mod:`lbw.record.dataset` (a sample of a collected drive), :mod:`lbw.record.verify`
(reading back) and :mod:`lbw.record.viewer` (the web viewer's files, served on loopback; it needs
only the installed wheel, not the SDK). Importing this package imports none of them.
"""
