"""Figures and the report: ``plots`` (posterior predictive, pair plot, the shared
matplotlib helpers), ``paper_figures`` (the paper's analysis), ``analysis_plots`` (plan,
design, hold-out), ``dem_study`` (the DEM stiffness study's figure) and ``report`` (the
report page). Nothing is imported here: each module is imported by name, and matplotlib
only when a figure is drawn."""
