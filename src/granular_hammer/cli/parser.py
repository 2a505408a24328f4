"""The argument parser of ``granular-hammer``: one sub-parser per command, and one
helper for the options every sampling command shares, with its defaults from
:data:`granular_hammer.choices.SAMPLING`."""

from __future__ import annotations

import argparse

from granular_hammer import choices
from granular_hammer.cli import data_commands, fitting, planning
from granular_hammer.law_table import LAWS, PARAMETERS


def law_help() -> str:
    """The open-bed laws of the law table, what each infers and how it is solved."""
    return "; ".join(
        f"{law.name} ({'infers ' + ', '.join(law.parameter_names) + '; ' if law.parameters else ''}"
        f"{'closed form' if law.closed_form else 'quadrature'})"
        for law in LAWS if not law.uses_length)


KZ_POPULATION_HELP = ("shared (default, the paper's premise): one population K_z for "
                      "every experiment; per-law: the experiments under the Janssen-like law "
                      "scatter around their own population K_z_janssen (their K_z multiplies "
                      "lambda^2 exp(z/lambda), the open beds' z^2), with the same spread")


def draw_count(value: str):
    """``--draws``: a positive number, or ``auto``."""
    if value == "auto":
        return value
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of draws or auto, got {value!r}"
                                         ) from None


def acceptance(value: str) -> float:
    """``--target-accept``: a number strictly between 0 and 1."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {value!r}"
                                         ) from None
    if not 0.0 < number < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {value!r}")
    return number


def retry_acceptance(value: str):
    """``--retry-target-accept``: as ``--target-accept``, or ``none``."""
    return None if value == "none" else acceptance(value)


def add_sampling_options(parser, command: str) -> None:
    """The options of a command that samples (``infer``, ``compare``, ``holdout``):
    chains and their length, the sampler, seed, noise model, NUTS's acceptance targets,
    the chain method, the weight and the K_z population; defaults from
    ``SAMPLING[command]`` (every command's fits take the default path and its
    convergence rule)."""
    defaults = choices.SAMPLING[command]
    parser.add_argument("--chains", type=int, default=defaults.chains)
    parser.add_argument("--warmup", type=int, default=defaults.warmup,
                        help="warm-up iterations per chain (from the Laplace start; "
                             f"default {defaults.warmup})")
    if defaults.draws == "auto":
        parser.add_argument("--draws", type=draw_count, default="auto",
                            help="draws per chain, or auto (the default): until every "
                                 "variable the verdict judges (population level, each "
                                 "experiment's K_v and K_z) has R-hat <= 1.01 and bulk and "
                                 "tail ESS >= 400 (at most --max-draws per chain); --warmup "
                                 "1000 --draws 1000 is the old fixed length")
    else:
        parser.add_argument("--draws", type=int, default=defaults.draws,
                            help=f"draws per chain (default {defaults.draws})")
    parser.add_argument("--max-draws", type=int, default=choices.MAX_DRAWS,
                        help="with --draws auto: the most draws per chain")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--sampler", choices=choices.SAMPLERS, default="auto",
                        help="auto (default): with --draws auto, importance sampling at the "
                             "Laplace approximation where its checks hold (Pareto k-hat < "
                             "0.7, ESS >= 400 for every judged quantity), NUTS otherwise; "
                             "nuts: always NUTS; importance: importance sampling first, "
                             "whatever --draws")
    parser.add_argument("--noise", choices=("process", "measurement"), default="process",
                        help="process (default): impact-to-impact scatter plus photo error "
                             "(Kalman filter); it contains the measurement-only model at "
                             "scatter 0, so the data decide how much scatter there is. "
                             "measurement: independent photo error only")
    parser.add_argument("--target-accept", type=acceptance, default=choices.TARGET_ACCEPT,
                        help="NUTS's target acceptance probability (the step size's "
                             f"adaptation; default {choices.TARGET_ACCEPT:g})")
    parser.add_argument("--retry-target-accept", type=retry_acceptance,
                        default=choices.RETRY_TARGET_ACCEPT,
                        help="a fit with divergences is sampled once more, from the same "
                             "start, at this target (smaller steps) and keeps those draws "
                             f"(default {choices.RETRY_TARGET_ACCEPT:g}; none: never)")
    parser.add_argument("--chain-method", choices=choices.CHAIN_METHODS, default="parallel",
                        help="parallel (default): one CPU device per chain, run on threads "
                             "(2x faster than vectorized for 4 chains on 2 cores); "
                             "vectorized: all chains in one program, in lockstep")
    parser.add_argument("--weight", action="store_true",
                        help="include the weight m g of impactor and hammer (off in the "
                             "paper's model); plan uses what the fit used")
    parser.add_argument("--kz-population", choices=choices.FRICTION_POPULATIONS,
                        default="shared", help=KZ_POPULATION_HELP)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granular-hammer",
        description="Penetration of a cylinder into sand by successive impacts: simulate, "
                    "validate, infer and report.",
        epilog="Compiled programs are cached in $XDG_CACHE_HOME/granular-hammer/jax "
               "(~/.cache/...): later runs on data of the same shape skip most of the "
               "compilation. GRANULAR_HAMMER_JAX_CACHE=DIR moves the cache, "
               "GRANULAR_HAMMER_JAX_CACHE=off disables it.")
    sub = parser.add_subparsers(dest="command", required=True)
    verbosity = argparse.ArgumentParser(add_help=False)
    group = verbosity.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_true",
                       help="no progress messages on stderr (results and errors only)")
    group.add_argument("-v", "--verbose", action="store_true",
                       help="debugging messages too (the package's logger at DEBUG)")

    sim = sub.add_parser("simulate", parents=[verbosity],
                         help="simulate a data set from an experiment table")
    sim.add_argument("experiments_csv", help="experiments.csv (or a data-set folder)")
    sim.add_argument("--kv", type=float, required=True, help="inertial prefactor K_v")
    sim.add_argument("--kz", type=float, required=True, help="friction prefactor K_z")
    sim.add_argument("--lambda-m", type=float, default=None,
                     help="Janssen length lambda [m]: use the confined law everywhere")
    sim.add_argument("--law", choices=choices.OPEN_LAWS, default="lateral",
                     help="friction law (without --lambda-m): "
                          + "; ".join(f"{law.name}: {law.description}" for law in LAWS
                                      if not law.uses_length))
    for parameter in PARAMETERS.values():  # the law table's: --kp, --exponent, --hardening
        owners = ", ".join(law.name for law in LAWS if law.owns(parameter.name))
        sim.add_argument(f"--{parameter.option}", type=float, default=parameter.neutral,
                         dest=f"law_{parameter.name}", metavar=parameter.name,
                         help=f"{parameter.description} ({owners}; default "
                              f"{parameter.neutral:g})")
    sim.add_argument("--impacts", type=int, default=125, help="blows per experiment")
    sim.add_argument("--noise-mm", type=float, default=0.0,
                     help="sd of the depth measurement error [mm]; 0 = the model exactly")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--solver", choices=["diffrax", "closed_form", "quadrature"],
                     default="diffrax", help="one-impact solver (same model)")
    sim.add_argument("--method", dest="solver", choices=["diffrax", "closed_form", "quadrature"],
                     help=argparse.SUPPRESS)  # the old name of --solver
    sim.add_argument("--weight", action="store_true",
                     help="include the weight m g (off in the paper's model)")
    sim.add_argument("--out", required=True, help="output data-set folder")
    sim.set_defaults(func=data_commands.simulate)

    val = sub.add_parser("validate", parents=[verbosity],
                         help="check a data set and summarise it")
    val.add_argument("data_dir", nargs="?", default=None)
    val.set_defaults(func=data_commands.validate)
    inf = sub.add_parser("infer", parents=[verbosity],
                         help="posterior of K_v, K_z (and lambda) from a data set")
    inf.add_argument("data_dir", nargs="?", default=None,
                     help="data-set folder (default: the shipped synthetic replica)")
    inf.add_argument("--out", required=True, help="output folder")
    inf.add_argument("--model", choices=choices.MODELS, default="auto",
                     help="where the Janssen-like law applies; auto: where d/D >= 0.3")
    inf.add_argument("--law", choices=choices.OPEN_LAWS, default="lateral",
                     help="friction law elsewhere: " + law_help())
    add_sampling_options(inf, "infer")
    inf.add_argument("--no-hierarchical", dest="hierarchical", action="store_false",
                     help="pool all experiments (one K_v, one K_z)")
    inf.add_argument("--hierarchy", choices=choices.HIERARCHIES,
                     default="auto",
                     help="parameterisation of the hierarchy (the same model): data-centred "
                          "(no funnel when the preparations agree, as on clean data), classic "
                          "(K_z centred; efficient when they differ); auto chooses from "
                          "no-pooling fits of each series and says which")
    inf.add_argument("--lambda", dest="lambda_mode", choices=["janssen", "free"],
                     default="janssen",
                     help="janssen: lambda = (lambda/D) D with one inferred ratio; free: one "
                          "lambda per container")
    inf.add_argument("--solver", choices=choices.SOLVERS,
                     default="auto",
                     help="one-impact solver inside the likelihood (same model); auto: the "
                          "closed form where the law has one, else the same solution in "
                          "integral form by quadrature; diffrax: the ODE integrator")
    inf.set_defaults(func=fitting.infer)

    rep = sub.add_parser("report", parents=[verbosity],
                         help="the paper's analysis: master curve, z_c and N_c "
                              "scaling, alpha vs d/D, figures and a report page")
    rep.add_argument("source", nargs="?", default=None,
                     help="a data-set folder, or an `infer` output folder (adds the posterior); "
                          "default: the shipped synthetic replica")
    rep.add_argument("--out", required=True, help="output folder")
    rep.set_defaults(func=data_commands.report)

    cmp_ = sub.add_parser("compare", parents=[verbosity],
                         help="unbounded vs confined friction: PSIS-LOO and "
                              "leave-future-out, per experiment and overall")
    cmp_.add_argument("data_dir", nargs="?", default=None)
    cmp_.add_argument("--out", required=True)
    cmp_.add_argument("--models", default="unbounded,confined",
                      help="candidates, comma separated: where the Janssen-like law applies "
                           "(unbounded, confined, auto) or friction laws ("
                           + ", ".join(law.name for law in LAWS) + ")")
    cmp_.add_argument("--laws", default=None,
                      help="friction laws to rank, e.g. lateral,power,lateral+tip (with "
                           "--model's placement of the Janssen-like law); replaces --models. "
                           "A candidate ending in @shared or @per-law sets its K_z "
                           "population (--kz-population), e.g. "
                           "lateral+hardening@shared,lateral+hardening@per-law")
    cmp_.add_argument("--model", choices=choices.MODELS, default="auto",
                      help="with --laws: where the Janssen-like law applies")
    add_sampling_options(cmp_, "compare")
    cmp_.add_argument("--fraction", type=float, default=0.5,
                      help="leave-future-out: fit the first FRACTION of each series")
    cmp_.add_argument("--no-lfo", dest="lfo", action="store_false",
                      help="PSIS-LOO only (half the fits)")
    cmp_.add_argument("--no-hierarchical", dest="hierarchical", action="store_false")
    cmp_.set_defaults(func=fitting.compare)

    plan = sub.add_parser(
        "plan", parents=[verbosity],
        help="from a posterior: blows needed to reach a depth, or the drop height "
             "that reaches it in N blows, with credible intervals")
    plan.add_argument("posterior_dir", help="an `infer` output folder (posterior.nc)")
    plan.add_argument("--target-depth-m", type=float, required=True, help="depth to reach [m]")
    plan.add_argument("--impactor-diameter-m", type=float, required=True)
    plan.add_argument("--impactor-mass-kg", type=float, required=True)
    plan.add_argument("--hammer-mass-kg", type=float, required=True)
    plan.add_argument("--bulk-density-kg-m3", type=float, required=True)
    plan.add_argument("--drop-height-m", type=float, default=None,
                      help="drop height [m] (asks: how many blows?)")
    plan.add_argument("--impacts", type=int, default=None,
                      help="number of blows (asks: which drop height?)")
    plan.add_argument("--container-diameter-m", type=float, default=None,
                      help="D [m]; omit for an unbounded bed")
    plan.add_argument("--initial-depth-m", type=float, default=0.05)
    plan.add_argument("--max-impacts", type=int, default=2000,
                      help="search range for the number of blows")
    plan.add_argument("--draws", type=int, default=1000, help="posterior draws to use")
    plan.add_argument("--seed", type=int, default=0)
    plan.add_argument("--law", choices=choices.OPEN_LAWS, default=None,
                      help="friction law of an open bed (default: the one the fit used)")
    plan.add_argument("--out", required=True, help="output folder")
    plan.set_defaults(func=planning.plan)
    des = sub.add_parser(
        "design", parents=[verbosity],
        help="which experiment next: rank candidate set-ups by the expected "
             "information gain of one more series (Fisher information of the "
             "model from the posterior)")
    des.add_argument("posterior_dir", help="an `infer` output folder (posterior.nc)")
    des.add_argument("--out", required=True)
    des.add_argument("--candidates", default=None,
                     help="CSV of set-ups: the experiments.csv columns plus `impacts` "
                          "(default: a grid of drop height x impactor diameter x container "
                          "around the fitted set-ups)")
    des.add_argument("--target", default="K_v,K_z",
                     choices=["K_v,K_z", "K_v/K_z", "K_v", "K_z", "lambda/D", "K_z_janssen"])
    des.add_argument("--impacts", type=int, default=None,
                     help="blows per candidate of the default grid (default: the campaign's "
                          "median)")
    des.add_argument("--draws", type=int, default=16, help="posterior draws to average over")
    des.add_argument("--seed", type=int, default=0)
    des.set_defaults(func=planning.design)
    hold = sub.add_parser(
        "holdout", parents=[verbosity],
        help="leave one set-up out: fit the others, predict its whole series "
             "(a new bed preparation from the hierarchy) and count the blows "
             "inside the 94%% predictive band")
    hold.add_argument("data_dir", nargs="?", default=None)
    hold.add_argument("--out", required=True)
    hold.add_argument("--only", default=None, help="comma-separated experiment ids to hold out")
    hold.add_argument("--leave", choices=choices.HOLDOUT_LEAVE, default="setup",
                      help="setup (default): leave out every series of the held-out set-up "
                           "(same impactor, hammer, drop, container and z0; its other bed "
                           "preparations too); series: only the held-out series; "
                           "diameter: every series with its impactor diameter (a new "
                           "impactor)")
    hold.add_argument("--model", choices=choices.MODELS, default="auto")
    hold.add_argument("--law", choices=choices.OPEN_LAWS, default="lateral")
    add_sampling_options(hold, "holdout")
    hold.set_defaults(func=fitting.holdout)

    dem = sub.add_parser(
        "dem", parents=[verbosity],
        help="virtual experiments: run a DEM campaign spec (LAMMPS, the dem extra) "
             "and write it as a data set; resumes where it stopped")
    dem.add_argument("spec", help="campaign spec (TOML), e.g. data/dem/spec.toml")
    dem.add_argument("--out", required=True, help="output folder (data set, state, restarts)")
    dem.add_argument("--only", default=None, help="comma-separated series ids to run")
    dem.add_argument("--max-blows", type=int, default=None,
                     help="stop each series after this many more blows")
    dem.add_argument("--hours", type=float, default=None,
                     help="stop starting new blows after this many hours")
    dem.add_argument("--threads", type=int, default=1, help="OpenMP threads for LAMMPS")
    dem.add_argument("--checks", action="store_true",
                     help="instead of the series: the grains' angle of repose and a steel "
                          "ball dropped from three heights, against Uehara's law "
                          "(checks.json)")
    dem.set_defaults(func=data_commands.dem)
    return parser


__all__ = ["KZ_POPULATION_HELP", "acceptance", "add_sampling_options", "build_parser",
           "draw_count", "retry_acceptance"]
