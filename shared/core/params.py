"""Model parameters: frozen records with the paper's values or our documented defaults.

Each default and each description is written here once: the layout file's ``model`` section
(:mod:`shared.layout_file`, ``docs/layout.schema.json``) is generated from these records, their
field defaults and the ``Attributes:`` of their docstrings. Field metadata says what a file
may set: ``choices`` (the only values allowed) and ``file=False`` (not a key of the file).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from shared.core.actions import CONNECTIVITIES


@dataclass(frozen=True)
class ModelParams:
    """Parameters of the offline MDP build (vision, planning, rewards, value iteration).

    Attributes:
        fov_deg: Field of view, degrees, centred on the heading (paper: not given; 120).
        vision_range_m: Sight range in metres between cell centres; ``None`` = unlimited.
        slip_eps: Slip probability of the realisation matrix (paper: 0.1).
        gamma: Discount factor of value iteration (paper: not given; see ``docs/model.md``).
        eps_r: Base cost of every action in the reward ``-(eps_r + |dtheta|)`` (paper: "a small
            number"; see ``docs/model.md``).
        eta: Value-iteration stop threshold on the summed absolute change (paper: 0.01).
        max_iterations: Safety cap on value-iteration sweeps.
        goal_reward: Reward on entering the goal (paper: pi; fixed, not a layout-file key).
        connectivity: Extension: moves of the MDP and of the pose-to-action rules. 4 (the
            paper): ``up, down, left, right``; 8: also the four diagonal moves (no corner
            cutting), each costing ``sqrt 2 eps_r`` (see ``docs/model.md``, "Extensions").
    """

    fov_deg: float = 120.0
    vision_range_m: float | None = None
    slip_eps: float = 0.1
    gamma: float = 0.999
    eps_r: float = 3.0
    eta: float = 0.01
    max_iterations: int = 100_000
    goal_reward: float = field(default=math.pi, metadata={"file": False})
    connectivity: int = field(default=4, metadata={"choices": CONNECTIVITIES})

    def __post_init__(self) -> None:
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"fov_deg must be in (0, 360], got {self.fov_deg}")
        if self.vision_range_m is not None and not self.vision_range_m > 0.0:
            raise ValueError(f"vision_range_m must be positive or None, got {self.vision_range_m}")
        if not 0.0 <= self.slip_eps <= 0.5:
            raise ValueError(f"slip_eps must be in [0, 0.5], got {self.slip_eps}")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {self.gamma}")
        if not self.eps_r >= 0.0:
            raise ValueError(f"eps_r must be >= 0, got {self.eps_r}")
        if not self.eta > 0.0:
            raise ValueError(f"eta must be positive, got {self.eta}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.connectivity not in CONNECTIVITIES:
            raise ValueError(f"connectivity must be 4 or 8, got {self.connectivity}")

    @property
    def fov_rad(self) -> float:
        """Field of view in radians."""
        return math.radians(self.fov_deg)

    def as_dict(self) -> dict[str, object]:
        """Plain mapping of every field (for hashing and display)."""
        return asdict(self)


INFERENCES = ("viterbi", "forward", "planning")
COURSE_GATES = ("value", "distance")
"""The named inference modes of :class:`HmmParams` (``"viterbi"``: the paper)."""


@dataclass(frozen=True)
class HmmParams:
    """Hidden-Markov-model constants (the paper's Fig. 5 values).

    Attributes:
        goal_stay: P(goal -> same goal) (paper: 0.8).
        goal_to_unknown: P(goal -> unknown) (paper: alpha = 0.2).
        unknown_stay: P(unknown -> unknown) (paper: gamma = 0.65).
        unknown_to_goals: Total P(unknown -> any goal), split evenly (paper: 3 x beta = 0.3).
        unknown_to_irrational: P(unknown -> irrational) (paper: 0.05).
        irrational_stay: P(irrational -> irrational) (paper: 0.9).
        irrational_to_unknown: P(irrational -> unknown) (paper: delta = 0.1).
        window: Number of recent observation vectors averaged into phi (paper: 3).
        phi_threshold: phi above which the agent is taken as goal-directed (paper: 0.5).
        unknown_emission_rational: tanh argument of the unknown state when phi > threshold (0.55).
        unknown_emission_irrational: tanh argument of the unknown state otherwise (0.1).
        goal_switch: Extension, off by default: total P(goal -> another goal), split evenly
            over the other ``N - 1`` goals (the paper allows a change of goal only through
            ``unknown``). The goal row must still sum to 1: ``goal_stay + goal_to_unknown +
            goal_switch = 1``. With one goal it is added to ``goal_stay``.
        observation_gain: Extension (1 = the paper): the goal entries of the emission row are
            ``tanh(gain * O)`` (``tanh(gain * O / 2)`` below the threshold), a sharper (> 1) or
            softer (< 1) response to the observation vector.
        emission_power: Extension (1 = the paper): the emission row is raised to this power
            before normalising (a tempered likelihood: > 1 sharper, < 1 softer).
        stay_holds_belief: Extension (off = the paper): a ``stay`` action is not evidence; the
            belief, the ``phi`` window and the step's probabilities stay as they were.
        inference: ``"viterbi"`` (the paper: ``delta_t`` = the normalised Viterbi scores) or,
            as extensions, ``"forward"``: the normalised forward probabilities
            ``alpha_t ∝ (alpha_{t-1} T) * B'_t`` (every path summed instead of the best one),
            or ``"planning"``: Bayesian inverse planning on the tables
            (:mod:`shared.core.inverse`; the paper's transitions, ``phi`` and emission rows
            are then not used, only the ``"planning"``-only fields below and
            ``stay_holds_belief``).
        rationality: ``"planning"`` only: ``β`` of ``P(a | s, g) ∝ exp(β Q_g(s, a))``, in
            inverse value units of the tables.
        turn_rationality: ``"planning"`` only: ``β`` on turn steps (a recognised turn is
            mostly the pose's heading settling; 0 makes a turn no evidence between goals).
        course_rationality: ``"planning"`` only: ``κ`` of ``unknown`` (heading for a place not
            in the list, keeping its course): ``P(a) ∝ exp(κ cos(φ_a − θ))``.
        lapse: ``"planning"`` only: lapse rate ``ε`` in ``[0, 1)``: the share of a goal's
            action likelihood spread evenly over the available actions,
            ``P(a | s, g) = (1 − ε) Boltzmann + ε / |available(s)|`` (a walker heading for a
            goal sometimes steps aside; 0: purely Boltzmann-rational).
        course_keeping: ``"planning"`` only: ``ρ`` in ``[0, 1)``, the probability that a
            walker heading for a goal keeps its course (the move along its heading) where that
            move still leads to the goal (``course_gate``); 0: no course keeping
            (:mod:`shared.core.inverse`).
        course_gate: ``"planning"`` only: when the course move still leads to the goal.
            ``"value"``: its value is within ``course_slack`` of the best move's;
            ``"distance"``: it is the first move of a shortest path to the goal (the target
            cell is closer by exactly the move's length: 4-connected steps, or octile cells
            with connectivity 8), whatever the vision bias of the tables.
        course_slack: ``"planning"`` only, with ``course_gate`` ``"value"``: ``τ`` (>= 0,
            value units of the tables): how far below the best move's value the course move
            may be and still lead to the goal.
        goal_hazard: ``"planning"`` only: per-step probability ``h`` that the hidden state is
            redrawn from the reset distribution (a change of goal, of mind, of behaviour).
        prior_unknown: ``"planning"`` only: mass of ``unknown`` in the reset distribution
            (also the initial belief); the goals share ``1 - prior_unknown -
            prior_irrational`` evenly.
        prior_irrational: ``"planning"`` only: mass of ``irrational`` in the reset distribution.
    """

    goal_stay: float = 0.8
    goal_to_unknown: float = 0.2
    unknown_stay: float = 0.65
    unknown_to_goals: float = 0.3
    unknown_to_irrational: float = 0.05
    irrational_stay: float = 0.9
    irrational_to_unknown: float = 0.1
    window: int = 3
    phi_threshold: float = 0.5
    unknown_emission_rational: float = 0.55
    unknown_emission_irrational: float = 0.1
    goal_switch: float = 0.0
    observation_gain: float = 1.0
    emission_power: float = 1.0
    stay_holds_belief: bool = False
    inference: str = field(default="viterbi", metadata={"choices": INFERENCES})
    rationality: float = 1.0
    turn_rationality: float = 0.2
    course_rationality: float = 2.0
    lapse: float = 0.0
    course_keeping: float = 0.0
    course_gate: str = field(default="value", metadata={"choices": COURSE_GATES})
    course_slack: float = 0.5
    goal_hazard: float = 0.02
    prior_unknown: float = 0.1
    prior_irrational: float = 0.05

    def __post_init__(self) -> None:
        rows = {
            "goal": self.goal_stay + self.goal_to_unknown + self.goal_switch,
            "unknown": self.unknown_stay + self.unknown_to_goals + self.unknown_to_irrational,
            "irrational": self.irrational_stay + self.irrational_to_unknown,
        }
        for name, total in rows.items():
            if not math.isclose(total, 1.0, abs_tol=1e-9):
                raise ValueError(f"HMM transitions out of {name!r} sum to {total}, not 1")
        if self.inference not in INFERENCES:
            raise ValueError(f"inference must be one of {INFERENCES}, got {self.inference!r}")
        if not self.rationality > 0.0:
            raise ValueError(f"rationality must be positive, got {self.rationality}")
        if not (self.turn_rationality >= 0.0 and self.course_rationality >= 0.0):
            raise ValueError("turn_rationality and course_rationality must be >= 0")
        if self.course_gate not in COURSE_GATES:
            raise ValueError(f"course_gate must be one of {COURSE_GATES}, got {self.course_gate!r}")
        if not 0.0 <= self.lapse < 1.0:
            raise ValueError(f"lapse must be in [0, 1), got {self.lapse}")
        if not (0.0 <= self.course_keeping < 1.0 and self.course_slack >= 0.0):
            raise ValueError(
                "course_keeping must be in [0, 1) and course_slack >= 0, got "
                f"{self.course_keeping} and {self.course_slack}"
            )
        if not 0.0 < self.goal_hazard < 1.0:
            raise ValueError(f"goal_hazard must be in (0, 1), got {self.goal_hazard}")
        if not (
            self.prior_unknown >= 0.0
            and self.prior_irrational > 0.0
            and self.prior_unknown + self.prior_irrational < 1.0
        ):
            raise ValueError(
                "prior_unknown >= 0, prior_irrational > 0 and their sum < 1 are required, got "
                f"{self.prior_unknown} and {self.prior_irrational}"
            )
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")
        if not 0.0 <= self.goal_switch <= 1.0:
            raise ValueError(f"goal_switch must be in [0, 1], got {self.goal_switch}")
        if not self.observation_gain > 0.0:
            raise ValueError(f"observation_gain must be positive, got {self.observation_gain}")
        if not self.emission_power > 0.0:
            raise ValueError(f"emission_power must be positive, got {self.emission_power}")


@dataclass(frozen=True)
class TrackingParams:
    """Turning pose samples into discrete actions.

    Attributes:
        stay_after_s: No change of discrete state for this long becomes one ``stay`` action.
        max_stays_per_gap: Cap on ``stay`` actions emitted for one long gap between samples.
        cell_hysteresis: Fraction of a cell a pose must pass beyond the current cell's edge
            before the cell changes (suppresses flapping at boundaries).
        heading_hysteresis_deg: Degrees beyond the half-sector (22.5 deg) the heading must turn
            before the heading index changes.
        max_speed_mps: Faster apparent motion than this (plus one cell of slack) is a jump.
        min_motion_m: Displacement needed to take the heading from motion when none is given.
    """

    stay_after_s: float = 1.0
    max_stays_per_gap: int = 10
    cell_hysteresis: float = 0.2
    heading_hysteresis_deg: float = 5.0
    max_speed_mps: float = 3.0
    min_motion_m: float = 0.2

    def __post_init__(self) -> None:
        if not self.stay_after_s > 0:
            raise ValueError(f"stay_after_s must be positive, got {self.stay_after_s}")
        if not 0.0 <= self.cell_hysteresis < 0.5:
            raise ValueError(f"cell_hysteresis must be in [0, 0.5), got {self.cell_hysteresis}")
        if not 0.0 <= self.heading_hysteresis_deg < 22.5:
            raise ValueError("heading_hysteresis_deg must be in [0, 22.5)")
        if not self.max_speed_mps > 0:
            raise ValueError(f"max_speed_mps must be positive, got {self.max_speed_mps}")
        if self.max_stays_per_gap < 1:
            raise ValueError("max_stays_per_gap must be >= 1")
