"""Analyses on data and posteriors: the paper's scaling fits (``phenomenology``), the
number of blows or the drop height to reach a depth (``plan``), which experiment next
(``design``) and leave-one-out prediction (``holdout``). Nothing is imported here:
each module is imported by name."""
