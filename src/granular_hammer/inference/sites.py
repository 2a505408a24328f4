"""Names of the numpyro sites and posterior variables, defined once.

Every module that writes or reads a posterior (the model, its conversion to ArviZ,
summaries, comparison, planning, the report, figures) uses these constants. netCDF
forbids '/' in variable names: :data:`DISPLAY_NAMES` gives the physicist's names of
the summary rows.
"""

# Population level
LOG_K_V = "log_K_v"
LOG_K_Z = "log_K_z"
K_V = "K_v"
K_Z = "K_z"
RATIO = "K_v_over_K_z"
A = "A"
B = "B"
NOISE = "sigma_m"
TAU_K_V_SIGNED = "tau_K_v_signed"
TAU_K_V = "tau_K_v"
TAU_K_Z_SIGNED = "tau_K_z_signed"
TAU_K_Z = "tau_K_z"
SCATTER_SIGNED = "increment_scatter_signed"
SCATTER = "increment_scatter"
LAMBDA_OVER_D = "lambda_over_D"
LAMBDA = "lambda_m"
TIP_SIGNED = "K_p_signed"
TIP = "K_p"
EXPONENT = "n"
HARDENING = "beta"  # the +hardening laws: blow N meets N^beta times the friction
# --kz-population per-law: the Janssen-law experiments' own population K_z (it
# multiplies lambda^2 exp(z/lambda), not z^2: another quantity than the open beds' K_z)
LOG_K_Z_JANSSEN = "log_K_z_janssen"
K_Z_JANSSEN = "K_z_janssen"

# Per experiment
EPS_K_V = "eps_K_v"
EPS_K = "eps_K"  # (experiment, 2): log K_v, log K_z in the data-centred form
LOG_K_V_EXPERIMENT = "log_K_v_experiment"
LOG_K_Z_EXPERIMENT = "log_K_z_experiment"
K_V_EXPERIMENT = "K_v_experiment"
K_Z_EXPERIMENT = "K_z_experiment"
LAMBDA_EXPERIMENT = "lambda_experiment_m"
CROSSOVER_DEPTH = "z_c_m"
CROSSOVER_IMPACTS = "N_c"

# Observations
DEPTH = "depth"
DEPTH_MODEL = "depth_model"

EXPERIMENT_SITES = frozenset({K_V_EXPERIMENT, K_Z_EXPERIMENT, EPS_K_V, EPS_K,
                              LOG_K_V_EXPERIMENT, LOG_K_Z_EXPERIMENT,
                              CROSSOVER_DEPTH, CROSSOVER_IMPACTS, LAMBDA_EXPERIMENT})
"""Variables with one value per experiment (dimension ``experiment``)."""

SUMMARY_HEAD = [K_V, K_Z, RATIO, A, B, NOISE, SCATTER, TAU_K_V, TAU_K_Z, LAMBDA_OVER_D, LAMBDA,
                K_Z_JANSSEN, TIP, EXPONENT, HARDENING]
"""Summary rows, in order, before the per-experiment ones."""

DISPLAY_NAMES = {RATIO: "K_v/K_z", LAMBDA_OVER_D: "lambda/D"}
"""Summary rows use the physicist's names."""

KEY_ROWS = [DISPLAY_NAMES.get(name, name)
            for name in (K_V, K_Z, RATIO, A, B, LAMBDA_OVER_D, K_Z_JANSSEN, TIP, EXPONENT,
                         HARDENING, SCATTER, NOISE)]
"""The summary rows that the command line and the report show first."""
