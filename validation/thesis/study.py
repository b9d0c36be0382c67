"""``stewart study thesis``: the thesis's section V simulation experiments, rebuilt.

Six experiments, each run on two plants: the exact reduced ball model (``reduced``, the
analogue of the thesis's nonlinear SIL model) and the full Pinocchio model with the servo
model, loops and rolling ball (``full``, which the thesis could not run):

1. ``stabilisation`` (V-A1, Fig. 8, Table I): the ball from ``x = 0.05 m`` to the centre,
   PD vs MPC vs aggressive MPC, no noise, no preview.
2. ``disturbance`` (V-A2, Fig. 9): the ball held at the centre, the plate angles pushed by
   0.1 rad for the first 0.1 s.
3. ``obstacle`` (V-A3, Fig. 10): a setpoint across a keep-out circle of radius 0.05 m,
   without the (soft) constraint, with it alone (braking at the circle), and with it and
   a reference round the circle (the settings file's default).
4. ``square`` (V-A4, Fig. 11): the square trajectory with a 20-sample preview, MPC vs PID.
5. ``offset_free`` (V-B1, Fig. 12): stabilisation under a static offset
   ``d = (0.1, -0.1) rad`` with measurement and process noise, Kalman filter as the
   disturbance observer, offset-free MPC vs PID with integral action; repeated over noise
   seeds (Monte-Carlo).
6. ``offset_free_square`` (V-B2, Fig. 13): the square under the same offset, no noise.

Observers. Section V-A turns "observer effects" off: on the reduced plant the controllers
get the true ball state (:class:`~stewart.validation.sil.disturbances.TrueStateObserver`). On the
full plant the true plate-frame ball velocity also carries the fast relative motion that the
plate's own rotation gives the ball (the surface sits 15 mm above the joints' plane, the
ball centre 35 mm): a derivative term fed with it through the servo's lag lifts the ball
off the plate within 40 ms. The full-plant runs of V-A therefore use the noise-free Kalman
filter, which a real platform needs anyway.

Controllers (the printed values where they are sound, see the report for why not):

* ``pd``: eq. 17-18 with ``kp = 1 rad/m, kd = 0.5 rad s/m`` on the observer's velocity
  (:data:`stewart.control.factory.STABLE_PID`); ``pd-thesis``: the printed ``P = 15.2, D = 4.2``.
* ``pid`` (V-B, integral action): ``kp = 2.5, ki = 0.02`` per sample (4 per second),
  ``kd = 0.8`` on the observer's velocity through a 0.05 s low-pass: the gains
  ``stewart study pid-search`` finds (docs/pid_search.md), which hold the ball in every
  V-B run on the full model (8 seeds of V-B1, V-B2, and 8 fresh V-B1 seeds). The printed
  ``P = 15.2, I = 1, D = 4.2`` cannot: with the ball centre 35 mm above the plate's axis
  the plant's gain never falls below ``5/7 (h + 2 r / 5)``, so ``kd = 4.2`` keeps the
  loop's gain at 4 up to the sampling limit (a derivative filter that cuts it costs the
  phase their 28 rad/s crossover needs); on the full model they lose the ball within
  0.5 s even without noise.
* ``mpc``: section V's "standard" weights ``Q = (5, 2, 0)`` per axis, ``R = 0.2``.
* ``ampc``: "heavy penalty on the position error": ``Q = (50, 2, 0)`` (the thesis gives
  no values; ten times the position weight).
* ``pmpc``, ``pmpc-preview``, ``pmpc-of``, ``pmpc-of-preview``: the MPC and the offset-free
  MPC on the platform model (:mod:`stewart.control.controllers.mpc_platform`) with the
  settings file's ``[platform_model]`` and ``[platform_mpc]`` (by default the identified
  servo lag and delay, the pivot height, the compliance, ``Q = (500, 5, 0)`` per axis;
  docs/platform_mpc.md says why the weights are stiffer than the thesis's). Each run names
  a model variant (:data:`MODEL_VARIANTS`): on each plant by default the effects that plant
  has (:data:`PLANT_VARIANT`: the reduced plant's pivot, the full plant's all); with
  ``StudySettings.variants`` the full plant also runs each option alone (the
  model-variant table). Their observer is the platform Kalman filter on the same model
  (``pkf``; ``pkf-vi-c1`` with VI-C1's time-varying disturbance weight), except where V-A
  gives the reduced plant's controllers the true state.

A settings file (``--settings``, :mod:`stewart.control.settings_file`) retunes the runs
where it applies: ``[pid]`` the ``pd`` runs, ``[mpc]`` every MPC (except ``preview``, which
each experiment sets), ``[obstacle]`` the obstacle experiment, ``[kalman]`` the Kalman
filter's weights (its outlier gate stays off); the printed gains (``pd-thesis``) and V-B's
``pid`` stay as they are. Without a file (or with the printed defaults) the runs are the
ones above.

Each run is a picklable :class:`RunSpec`; :func:`stewart.validation.thesis.parallel.run_specs`
runs them in parallel processes
with joblib, or on a Dask or Ray cluster when one is named.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from stewart.control.controllers.mpc import MPC, OffsetFreeMPC
from stewart.control.controllers.mpc_platform import (
    PlatformMPC,
    PlatformOffsetFreeMPC,
    PlatformSettings,
)
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.controllers.pid import PID, PIDSettings
from stewart.control.interfaces import Controller, Measurement, Observer, Plant
from stewart.control.loop import ControlLoop
from stewart.control.models.platform import PlatformModelSettings
from stewart.control.models.servo_lag import NO_LAG
from stewart.control.observers import kalman_platform
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.observers.outliers import OutlierSettings
from stewart.control.references import Reference, Setpoint, Square
from stewart.control.settings_file import DEFAULT_SETTINGS, ControlSettings
from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.exceptions import InputError, StewartError, plain
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams
from stewart.validation.sil.disturbances import (
    THESIS_PROCESS_NOISE,
    AngleDisturbance,
    DisturbedPlant,
    TrueStateObserver,
)
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    FullModelPlant,
    ReducedModelPlant,
    SensorSettings,
)

PLANTS = ("reduced", "full")
EXPERIMENTS = ("stabilisation", "disturbance", "obstacle", "square", "offset_free",
               "offset_free_square")

#: The thesis's static offset of section V-B, ``[d_beta, d_alpha]`` [rad].
THESIS_OFFSET = (0.1, -0.1)
#: Aggressive MPC's position weight (the thesis gives none; 10 x the standard 5).
AGGRESSIVE_POSITION_WEIGHT = 50.0
#: PID with integral action for section V-B: the gains of ``stewart study pid-search``
#: (module docstring, docs/pid_search.md).
OFFSET_PID = PIDSettings(kp=2.5, ki=0.02, kd=0.8, use_estimated_velocity=True,
                         derivative_filter=0.05)
#: The square of Figs. 11 and 13 (the thesis gives no size): side [m], time per side [s].
SQUARE_SIDE, SQUARE_SIDE_TIME = 0.1, 1.0
#: The keep-out circle of V-A3, with slack penalties ten times below the library's
#: defaults: with (1e4, 1e6) an MPC that only brakes at the circle brakes so hard (plate
#: swung from -0.04 to +0.2 rad in 40 ms) that on the full model the ball lifts off and
#: leaves the plate; with (1e3, 1e5) it intrudes about 8 mm and stays on. With the
#: reference round the circle and the offset estimate the ball keeps out and reaches the
#: set point (report, experiment 3).
OBSTACLE = ObstacleSettings(centre=(0.0, 0.0), radius=0.05, slack_linear=1e3,
                            slack_quadratic=1e5, planner="detour", offset_free=True)
#: Offset-free square: the ball waits at the first corner this long [s] (see the specs).
SQUARE_WARM_UP = 2.0
#: Fig. 10's start and setpoint (read off the figure, approximately) [m].
OBSTACLE_START, OBSTACLE_GOAL = (0.07, 0.02), (-0.07, -0.02)


#: The platform model's variants (the settings file's options, each alone, or all, or
#: none: eq. 21 with the platform MPC's weights and reference).
MODEL_VARIANTS = ("all", "lag", "pivot", "compliance", "eq21")
#: The variant whose effects each plant has: the reduced plant's plate follows the command
#: (no lag, no compliance) and turns about the pivot; the full plant has them all.
PLANT_VARIANT = {"reduced": "pivot", "full": "all"}
#: The platform controllers of each experiment and the observer of their full-plant runs.
PLATFORM_RUNS = {
    "stabilisation": (("pmpc", "pkf"),),
    "disturbance": (("pmpc", "pkf"),),
    "square": (("pmpc-preview", "pkf"),),
    "offset_free": (("pmpc-of", "pkf"), ("pmpc-of", "pkf-vi-c1")),
    "offset_free_square": (("pmpc-of-preview", "pkf"), ("pmpc-of-preview", "pkf-vi-c1")),
}


def model_variant(variant: str, model: PlatformModelSettings) -> PlatformModelSettings:
    """``model`` with only the options of ``variant`` (one of :data:`MODEL_VARIANTS`)."""
    keep = {"all": ("lag", "pivot", "compliance", "op"), "lag": ("lag",),
            "pivot": ("pivot",), "compliance": ("compliance",), "eq21": ()}
    if variant not in keep:
        raise InputError(f"model variant {plain(variant)}: allowed {MODEL_VARIANTS}")
    k = keep[variant]
    return replace(model, lag=model.lag if "lag" in k else NO_LAG,
                   transport_height=model.transport_height if "pivot" in k else 0.0,
                   compliance=model.compliance if "compliance" in k else 0.0,
                   operating_point=model.operating_point if "op" in k else (0.0, 0.0))


def controller(name: str, control: ControlSettings = DEFAULT_SETTINGS,
               variant: str = "all") -> Controller:
    """The study's controllers by name (module docstring), tuned by ``control``.

    ``variant``: the platform controllers' model variant (:data:`MODEL_VARIANTS`).
    """
    q_std = control.mpc.q
    aggressive = (AGGRESSIVE_POSITION_WEIGHT, q_std[1], AGGRESSIVE_POSITION_WEIGHT,
                  q_std[3], q_std[4], q_std[5])
    no_preview = control.mpc.replace(preview=False)
    preview = control.mpc.replace(preview=True)
    table: dict[str, Callable[[], Controller]] = {
        "pd": lambda: PID(control.pid),
        "pd-thesis": lambda: PID(PIDSettings(kp=15.2, ki=0.0, kd=4.2,
                                             use_estimated_velocity=True)),
        "pid": lambda: PID(OFFSET_PID),
        "mpc": lambda: MPC(no_preview),
        "ampc": lambda: MPC(no_preview.replace(q=aggressive)),
        "mpc-preview": lambda: MPC(preview),
        "offset-free-mpc": lambda: OffsetFreeMPC(no_preview),
        "offset-free-mpc-preview": lambda: OffsetFreeMPC(preview),
        "mpc-unconstrained-obstacle": lambda: MPC(no_preview),
        "obstacle-mpc": lambda: ObstacleMPC(no_preview.replace(solver=control.obstacle_solver),
                                            control.obstacle),
        "obstacle-mpc-direct": lambda: ObstacleMPC(
            no_preview.replace(solver=control.obstacle_solver),
            replace(control.obstacle, planner="direct", offset_free=False)),
    }
    platform = PlatformSettings(model=model_variant(variant, control.platform_model))
    for base, cls in (("pmpc", PlatformMPC), ("pmpc-of", PlatformOffsetFreeMPC)):
        for suffix, mpc in (("", no_preview), ("-preview", preview)):
            table[base + suffix] = functools.partial(cls, mpc.replace(q=control.platform_q),
                                                     platform)
    if name not in table:
        raise InputError(f"study controller {plain(name)}: allowed {sorted(table)}")
    return table[name]()


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run of an experiment (picklable, so it can run anywhere).

    Attributes:
        experiment, label: what it belongs to and its name in tables and plots.
        plant: "reduced" or "full".
        controller: a name of :func:`controller`.
        observer: "truth" (the plant's true state) or "kf" (the Kalman filter).
        reference: "setpoint" (``goal``) or "square".
        start: the ball's start [m]; goal: the setpoint [m].
        duration: [s].
        disturbance: the plate-angle disturbance and process noise.
        noise: touch-film noise [m] (standard deviation per axis).
        seed: noise seed (sensor and process noise).
        reference_start: when the square starts moving [s] (before: its first corner).
        integrator, physics_dt: the full plant's integration (``SimulationSettings``).
        control: the settings file's observers and controllers (module docstring).
        variant: the platform controllers' and filters' model variant
            (:data:`MODEL_VARIANTS`; ignored by the others).
    """

    experiment: str
    label: str
    plant: str
    controller: str
    observer: str
    reference: str
    start: tuple[float, float]
    goal: tuple[float, float]
    duration: float
    disturbance: AngleDisturbance = field(default_factory=AngleDisturbance)
    noise: float = 0.0
    seed: int = 0
    reference_start: float = 0.0
    integrator: str = SimulationSettings.integrator
    physics_dt: float = SimulationSettings.physics_dt
    control: ControlSettings = DEFAULT_SETTINGS
    variant: str = "all"

    def simulation(self) -> SimulationSettings:
        """The full plant's simulation settings (its integrator and step)."""
        return SimulationSettings(integrator=self.integrator, physics_dt=self.physics_dt)


@dataclass
class RunResult:
    """What a run gives back: the spec and the log's arrays (see stewart.control.ticklog.CHANNELS).

    ``true_state`` is the plant's ball state per tick (N, 4) (NaN after a failure);
    ``unreachable`` the ticks the disturbed pose could not be reached; ``events`` the full
    model's contact events; ``failure`` when and why the run stopped early ("" if not).
    """

    spec: RunSpec
    log: dict[str, np.ndarray]
    true_state: np.ndarray
    unreachable: int = 0
    events: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    failure: str = ""


@functools.lru_cache(maxsize=4)
def _model(params: PlatformParams) -> StewartModel:
    return build_model(params)


class _Recorder(Plant):
    """Records the plant's true state after every tick (for the metrics).

    A run whose ball leaves the plate (or whose plant cannot go on, e.g. servo angles that
    do not assemble) is stopped there: :attr:`failure` says when and why, and the plant is
    frozen for the rest of the run (the last measurement repeats, marked invalid).
    """

    def __init__(self, plant: Plant, half_size: np.ndarray) -> None:
        self.plant = plant
        self.control_dt = plant.control_dt
        self.half_size = half_size
        self.states: list[np.ndarray] = []
        self.failure = ""

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        m = self.plant.reset(ball)
        self.states = [self.plant.true_state()]
        self.failure = ""
        self._last = m
        self._t = 0.0
        return m

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        self._t += self.control_dt
        if not self.failure:
            try:
                m = self.plant.apply(servo_angles)
                state = self.plant.true_state()
            except StewartError as exc:
                self.failure = f"{self._t:.3f} s: {exc}"
            else:
                if np.any(np.abs(state[[0, 2]]) > self.half_size) or not np.all(
                        np.isfinite(state)):
                    self.failure = f"{self._t:.3f} s: the ball left the plate"
                else:
                    self.states.append(state)
                    self._last = m
                    return m
        self.states.append(np.full(4, np.nan))
        return Measurement(t=self._t, ball=self._last.ball, valid=False)

    def true_state(self) -> np.ndarray:
        return self.plant.true_state()


def _reference(spec: RunSpec) -> Reference:
    if spec.reference == "square":
        return Square(side=SQUARE_SIDE, side_time=SQUARE_SIDE_TIME,
                      start=spec.reference_start)
    return Setpoint(spec.goal)


def _observer(spec: RunSpec, plant: Plant) -> Observer:
    if spec.observer == "truth":
        return TrueStateObserver(plant)
    if spec.observer == "kf":
        # The thesis's weights; outlier gate off (no outliers are simulated here, and a
        # 3-sigma gate on a noise-free run would reject the first real moves).
        return KalmanFilter(replace(spec.control.kalman,
                                    outliers=OutlierSettings(enabled=False)))
    if spec.observer in ("pkf", "pkf-vi-c1"):
        schedule = kalman_platform.VI_C1_SCHEDULE if spec.observer == "pkf-vi-c1" else ()
        return kalman_platform.PlatformKalmanFilter(kalman_platform.PlatformKalmanSettings(
            replace(spec.control.kalman, outliers=OutlierSettings(enabled=False)),
            model_variant(spec.variant, spec.control.platform_model),
            disturbance_schedule=schedule))
    raise InputError(f"study observer {plain(spec.observer)}: allowed 'truth', 'kf', "
                     "'pkf', 'pkf-vi-c1'")


def run_one(params: PlatformParams, spec: RunSpec) -> RunResult:
    """Run one :class:`RunSpec`; returns its :class:`RunResult`."""
    import time

    t0 = time.perf_counter()
    stewart = _model(params)
    sensor = SensorSettings(noise=spec.noise, seed=spec.seed)
    if spec.plant == "reduced":
        inner: Plant = ReducedModelPlant(stewart, sensor)
    elif spec.plant == "full":
        inner = FullModelPlant(stewart, spec.simulation(), sensor=sensor)
    else:
        raise InputError(f"plant {plain(spec.plant)}: allowed {PLANTS}")
    plant: Plant = inner
    if spec.disturbance.active:
        plant = DisturbedPlant(inner, stewart, replace(spec.disturbance,
                                                       seed=spec.seed + 1000))
    recorder = _Recorder(plant, np.array(params.plate_size) / 2)
    loop = ControlLoop(params, recorder, _observer(spec, recorder),
                       controller(spec.controller, spec.control, spec.variant),
                       _reference(spec))
    log = loop.run(spec.duration, ball=spec.start).arrays()
    states = np.array(recorder.states[: len(log["t"])])
    events = [f"{e.t:.3f} s {e.kind}: {e.detail}" for e in inner.simulator.events] \
        if spec.plant == "full" else []
    return RunResult(spec, log, states, getattr(plant, "unreachable", 0), events,
                     time.perf_counter() - t0, recorder.failure)


# -- experiments ------------------------------------------------------------------------


@dataclass(frozen=True)
class StudySettings:
    """What to run.

    Attributes:
        experiments: a subset of :data:`EXPERIMENTS`.
        plants: a subset of :data:`PLANTS`.
        seeds: Monte-Carlo repetitions of the noisy experiment (``offset_free``).
        quick: shorter runs (for ``stewart validate --quick`` and the tests).
        laps: laps of the square (square experiments).
        integrator, physics_dt: the full plant's integration (``SimulationSettings``;
            the defaults are the simulator's).
        control: a settings file's observers and controllers (module docstring).
        variants: also run the platform controllers with each model variant alone on the
            full plant (the model-variant table; labels ``<controller>@<variant>``).
    """

    experiments: tuple[str, ...] = EXPERIMENTS
    plants: tuple[str, ...] = PLANTS
    seeds: int = 8
    quick: bool = False
    laps: int = 3
    integrator: str = SimulationSettings.integrator
    physics_dt: float = SimulationSettings.physics_dt
    control: ControlSettings = DEFAULT_SETTINGS
    variants: bool = True

    def __post_init__(self) -> None:
        for name, allowed in (("experiments", EXPERIMENTS), ("plants", PLANTS)):
            value = tuple(getattr(self, name))
            bad = [v for v in value if v not in allowed]
            if bad or not value:
                raise InputError(f"StudySettings.{name} = {value}: allowed a non-empty "
                                 f"subset of {allowed}")
            object.__setattr__(self, name, value)
        if not (isinstance(self.seeds, int) and 1 <= self.seeds <= 1000):
            raise InputError(f"seeds = {plain(self.seeds)}: allowed 1..1000")
        if not (isinstance(self.laps, int) and 1 <= self.laps <= 20):
            raise InputError(f"laps = {plain(self.laps)}: allowed 1..20")
        SimulationSettings(integrator=self.integrator, physics_dt=self.physics_dt)  # checks


def _observer_for(plant: str, noisy: bool) -> str:
    return "kf" if (plant == "full" or noisy) else "truth"


def experiment_specs(settings: StudySettings) -> list[RunSpec]:
    """Every run of the chosen experiments and plants."""
    s = settings
    out: list[RunSpec] = []
    lap = 4 * SQUARE_SIDE_TIME
    for plant in s.plants:
        obs = _observer_for(plant, noisy=False)
        if "stabilisation" in s.experiments:
            for c in ("pd", "pd-thesis", "mpc", "ampc"):
                out.append(RunSpec("stabilisation", c, plant, c, obs, "setpoint",
                                   (0.05, 0.0), (0.0, 0.0), 2.0 if s.quick else 4.0))
        if "disturbance" in s.experiments:
            pulse = AngleDisturbance(pulse=(0.1, 0.1), pulse_start=0.0, pulse_duration=0.1)
            for c in ("pd", "mpc", "ampc"):
                out.append(RunSpec("disturbance", c, plant, c, obs, "setpoint", (0.0, 0.0),
                                   (0.0, 0.0), 2.0 if s.quick else 3.0, pulse))
        if "obstacle" in s.experiments:
            for c in ("mpc-unconstrained-obstacle", "obstacle-mpc-direct", "obstacle-mpc"):
                out.append(RunSpec("obstacle", c.replace("mpc-unconstrained-obstacle",
                                                         "unconstrained"), plant, c, obs,
                                   "setpoint", OBSTACLE_START, OBSTACLE_GOAL,
                                   3.0 if s.quick else 6.0))
        if "square" in s.experiments:
            laps = 1.5 if s.quick else s.laps
            for c in ("mpc-preview", "pd"):
                out.append(RunSpec("square", c, plant, c, obs, "square",
                                   (SQUARE_SIDE / 2, -SQUARE_SIDE / 2), (0.0, 0.0),
                                   laps * lap))
        if "offset_free" in s.experiments:
            dist = AngleDisturbance(constant=THESIS_OFFSET,
                                    process_noise=THESIS_PROCESS_NOISE)
            for seed in range(s.seeds):
                for c in ("offset-free-mpc", "pid"):
                    out.append(RunSpec("offset_free", c, plant, c, "kf", "setpoint",
                                       (0.0, 0.0), (0.0, 0.0), 5.0 if s.quick else 8.0,
                                       dist, THESIS_MEASUREMENT_NOISE, seed))
        if "offset_free_square" in s.experiments:
            # The ball starts at the centre and the square 2 s later: started at the first
            # corner, 40 mm from the film's edge, with d pushing it there at 0.7 m/s^2, the
            # ball leaves the full model's plate before the filter has found d.
            dist = AngleDisturbance(constant=THESIS_OFFSET)
            laps = 1.5 if s.quick else max(s.laps, 4)
            for c in ("offset-free-mpc-preview", "pid"):
                out.append(RunSpec("offset_free_square", c, plant, c, "kf", "square",
                                   (0.0, 0.0), (0.0, 0.0), SQUARE_WARM_UP + laps * lap, dist,
                                   reference_start=SQUARE_WARM_UP))
    out = [new for spec in out for new in (spec, *_platform_specs(spec, s.variants))]
    return [replace(spec, integrator=s.integrator, physics_dt=s.physics_dt, control=s.control)
            for spec in out]


#: The controller of each experiment that the platform controllers run beside (same start,
#: reference, disturbance and seed).
TODAY = {"stabilisation": "mpc", "disturbance": "mpc", "square": "mpc-preview",
         "offset_free": "offset-free-mpc", "offset_free_square": "offset-free-mpc-preview"}


def _platform_specs(spec: RunSpec, variants: bool) -> list[RunSpec]:
    """The platform controllers' runs beside ``spec`` (none unless it is :data:`TODAY`'s).

    Labels: the controller, ``-vi-c1`` with the scheduled filter, ``@<variant>`` for the
    model-variant runs (the full plant, the first seed, :func:`variant_label`'s run).
    """
    if TODAY.get(spec.experiment) != spec.controller:
        return []
    out = []
    for name, observer in PLATFORM_RUNS[spec.experiment]:
        obs = "truth" if spec.observer == "truth" else observer
        label = name + ("-vi-c1" if obs == "pkf-vi-c1" else "")
        base = replace(spec, controller=name, observer=obs, label=label,
                       variant=PLANT_VARIANT[spec.plant])
        out.append(base)
        if (variants and spec.plant == "full" and spec.seed == 0
                and label == variant_label(spec.experiment)):
            out += [replace(base, label=f"{label}@{v}", variant=v)
                    for v in MODEL_VARIANTS if v != "all"]
    return out


def variant_label(experiment: str) -> str:
    """The label of the platform run of ``experiment`` that the model-variant runs repeat.

    The last of :data:`PLATFORM_RUNS`: for V-B the filter with VI-C1's schedule (without
    it the estimate of d wanders out of 10 % of d under the noise for seconds).
    """
    name, observer = PLATFORM_RUNS[experiment][-1]
    return name + ("-vi-c1" if observer == "pkf-vi-c1" else "")
