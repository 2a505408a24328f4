"""Names of the numpyro sites and posterior variables, defined once.

Every module that writes or reads a posterior (the model, its conversion to ArviZ,
summaries, comparison, planning, the report, figures) uses these constants. A law
parameter's site is its name in the law table (:mod:`granular_hammer.law_table`:
``K_p``, ``n``, ``beta``, and those of any registered law). netCDF forbids '/' in
variable names: :data:`DISPLAY_NAMES` gives the physicist's names of the summary rows.
"""

from granular_hammer.law_table import EXPONENT as _EXPONENT
from granular_hammer.law_table import HARDENING as _HARDENING
from granular_hammer.law_table import PARAMETERS as _PARAMETERS
from granular_hammer.law_table import TIP as _TIP

# Population level
LOG_K_V = "log_K_v"
LOG_K_Z = "log_K_z"
ETA_K = "eta_K"  # (2,): log K_v, log K_z whitened by the data (the data-centred form)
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
TIP = _TIP.name  # the law parameters of the package's laws (the table's names)
EXPONENT = _EXPONENT.name
HARDENING = _HARDENING.name  # the +hardening laws: blow N meets N^beta times the friction


def signed(name: str) -> str:
    """The site of a half-normal scale sampled signed (``|t|`` is the scale itself)."""
    return f"{name}_signed"


TIP_SIGNED = signed(TIP)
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

_HEAD = [K_V, K_Z, RATIO, A, B, NOISE, SCATTER, TAU_K_V, TAU_K_Z, LAMBDA_OVER_D, LAMBDA,
         K_Z_JANSSEN]

DISPLAY_NAMES = {RATIO: "K_v/K_z", LAMBDA_OVER_D: "lambda/D"}
"""Summary rows use the physicist's names."""


def law_parameters() -> list[str]:
    """The sites of every registered law parameter, in the table's order."""
    return list(_PARAMETERS)


def summary_head() -> list[str]:
    """Summary rows, in order, before the per-experiment ones: the population-level
    variables, then every law parameter."""
    return _HEAD + law_parameters()


def key_rows() -> list[str]:
    """The summary rows that the command line and the report show first."""
    return [DISPLAY_NAMES.get(name, name)
            for name in (K_V, K_Z, RATIO, A, B, LAMBDA_OVER_D, K_Z_JANSSEN, *law_parameters(),
                         SCATTER, NOISE)]
