"""Frozen configurations of the two curiosity modules: ICM (SPEC §6) and HCM (SPEC §7).

Every value SPEC §10 lists as a difference between the paper and the authors' code is a field here, so
each variant is one flag away. Defaults follow SPEC: the paper where it speaks, else what the authors'
code effectively ran.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from curiofly.config import check_ranges, ranged

__all__ = ["HCM_STATE_INDICES", "ComputeDtype", "HCMConfig", "ICMConfig"]

ComputeDtype = Literal["float32", "bfloat16", "auto"]

HCM_STATE_INDICES: tuple[int, ...] = (0, 1, 2, 9, 10, 11, 12, 13, 14, 15, 16, 17)
"""Observation entries of HCM's 12-number curiosity state: position x, y, z and the rotation matrix."""


def _check_choice(obj: object, name: str, allowed: tuple[object, ...]) -> None:
    value = getattr(obj, name)
    if value not in allowed:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {allowed}, got {value!r}")


@dataclass(frozen=True)
class ICMConfig:
    """Intrinsic Curiosity Module for continuous actions (Pathak et al. 2017; SPEC §6).

    Losses are ½ mean squared errors (the authors' reduction; the paper's ½‖·‖² differs by a constant
    factor per term). The bonus of step t is placed on r_int,t of the transition (s_t, a_t, s_{t+1}).
    """

    variant: Literal["paper", "authors"] = "paper"
    """'paper': one encoder φ shared by s_t and s_{t+1}, inverse + forward model, no decoder. 'authors':
    the authors' ICM exactly: separate (unshared) encoders for s_t and s_{t+1}, and L_F adds ½ mean of a
    reconstruction of s_{t+1} from φ̂ (Linear hidden -> O + ReLU); the bonus is then eta * L_F including
    that reconstruction term (requires bonus_form='mean_squared')."""
    bonus_form: Literal["mean_squared", "norm"] = "mean_squared"
    """'mean_squared': r_int = eta * ½ mean((φ̂ - φ)²), the form the authors' eta = 12 was tuned for.
    'norm': the paper's r_int = eta / 2 * ‖φ̂ - φ‖ (Euclidean norm over the features)."""
    eta: float = ranged(12.0, "(0, inf)")
    """Scale of the bonus. The authors' 12 = ALPHA1 1 x pathak coefficient 2 x second coefficient 6."""
    beta: float = ranged(0.7, "[0, 1]")
    """Weight of the forward loss in the training loss (1 - beta) L_I + beta L_F."""
    hidden: int = ranged(128, "[1, inf)")
    """Width of the encoder layers, of φ, and of the inverse and forward models (the authors' 128)."""
    encoder_layers: int = ranged(2, "[1, inf)")
    """Number of Linear + ReLU layers of the encoder (the authors' 2)."""
    buffer_size: int = ranged(65536, "[1, inf)")
    """FIFO capacity of the transition buffer, in transitions."""
    train_every: int = ranged(2, "[1, inf)")
    """Train when the PPO update number (0-based) is a multiple of this (HCM's schedule, as ran)."""
    train_steps: int = ranged(100, "[0, inf)")
    """Adam steps per scheduled training."""
    batch_size: int = ranged(512, "[1, inf)")
    """Minibatch size of each Adam step, drawn uniformly with replacement from the buffer."""
    learning_rate: float = ranged(1e-4, "(0, inf)")
    """Adam learning rate."""
    grad_clip: float = ranged(40.0, "(0, inf)")
    """Global-norm gradient clip of the whole ICM."""
    round_decimals: int | None = ranged(2, "[0, 6]")
    """Round the observations fed to ICM to this many decimals (the authors' 2); None disables."""
    compute_dtype: ComputeDtype = "float32"
    """Matmul precision: 'float32'; 'bfloat16' autocast; 'auto' = bfloat16 on a CPU with native bfloat16
    (AMX / AVX512-BF16), else float32. ICM is cheap, so exact float32 is the default."""
    inference_chunk: int = ranged(65536, "[1, inf)")
    """Transitions per forward pass when computing the bonus of a block (bounds temporary memory)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        _check_choice(self, "variant", ("paper", "authors"))
        _check_choice(self, "bonus_form", ("mean_squared", "norm"))
        if self.variant == "authors" and self.bonus_form != "mean_squared":
            raise ValueError("ICMConfig.bonus_form must be 'mean_squared' when variant='authors'")
        _check_choice(self, "compute_dtype", ("float32", "bfloat16", "auto"))


@dataclass(frozen=True)
class HCMConfig:
    """High-level Curiosity Module (the paper's contribution; SPEC §7).

    Per step, the curiosity state is 12 numbers (position + rotation matrix). At a centre step t with a
    full window s_{t-n} ... s_{t+n-1}: ζ_back = s_{t-n..t-1}, ζ_fwd = s_{t..t+n-1}, F_WP = three position
    differences, Γ = a reward segment. Sub-module A predicts ζ_fwd, sub-module B predicts Γ; each gives a
    bonus from its inverse and forward errors, the ensemble mean is scaled by alpha and spread over
    r_int,t±x with weight kappa^x (/ n).
    """

    segment_length: int = ranged(100, "[2, inf)")
    """n: environment steps per segment (1 s at 100 Hz). Even, since the encoder is a stride-2
    convolution. With the task's action_repeat R > 1, HCM works on the n / R observations of a segment
    (which must be even) and ``kappa`` applies per environment step (`hcm_config_for_repeat`)."""
    ensemble_size: int = ranged(5, "[1, inf)")
    """Networks per sub-module kind: this many of A and as many of B, independently initialised."""
    alpha: float = ranged(2.4, "[0, inf)")
    """alpha: scale of the curiosity reward. 2.4 = the authors' effective 12 / 5 [choice]. 0: r_int = 0 with
    HCM still trained and V_C still learned, the control that separates HCM's bonus from the second value
    head (the grid's 'ppo-2head' arm)."""
    beta: float = ranged(0.7, "[0, 1]")
    """Weight of the forward loss: (1 - beta) L_I + beta L_F, in training and in the paper's bonus."""
    bonus_form: Literal["paper", "code"] = "paper"
    """Bonus of each network: 'paper' (1 - beta) L_I + beta L_F; 'code' the authors' unweighted L_I + L_F."""
    ensemble_average: Literal["all", "first"] = "all"
    """'all': alpha x mean of all 2K bonuses (paper). 'first': alpha x mean of the first network of each
    kind only, the authors' list-concatenation slip (with alpha 2.4 it reproduces what they ran)."""
    kappa: float = ranged(0.9, "(0, 1)")
    """Decay of the spread: the bonus of step t adds to r_int,t±x with weight kappa^x, x = 0 ... n - 1
    (x in environment steps)."""
    spread_divide_by_n: bool = True
    """Divide the spread weights by n (the authors' 1/n); False drops it (weights kappa^x)."""
    reward_segment: Literal["paper", "code"] = "paper"
    """Γ: 'paper' r_ext over t ... t + n - 1 (same steps as ζ_fwd). 'code': the authors' episode-end
    rewards (r_ext where terminated, 0 elsewhere) over t - n/2 ... t + n/2 - 1. Note that with
    cross_episodes=False no segment holds an episode end there, so the 'code' Γ is then all zeros."""
    reward_segment_scale: float = ranged(1.0, "(0, inf)")
    """Γ holds this times r_ext. 1: the paper. A preset whose rewards are larger than the paper's (e.g.
    'fast', success 20,000) scales Γ back to the paper's magnitude, else HCM's reward-prediction errors,
    and with them its bonus, grow with the reward (the bonus squares the error)."""
    cross_episodes: bool = False
    """Let segments run across episode boundaries, as the authors' code did (a reset then looks like a
    jump in position). Default: a segment's 2n states lie within one episode [choice]; then an episode
    shorter than 2n steps yields no segment, so no bonus and no training data (a random policy's L2FC
    episodes last ~40 steps: HCM stays silent until episodes outlast 2n)."""
    carry_over: bool = True
    """Keep each copy's last steps from the previous rollout, so that segments span rollouts and every
    step becomes a centre once (those of a rollout's last n - 1 steps one rollout later)."""
    complete_bonus: bool = True
    """Every step PPO trains on carries its complete r_int: the run loop holds each rollout's last 2n - 2
    steps over to the next update (`HCM.lookahead`), by which time the centres whose spread reaches them
    have their whole future. False: those steps are trained at once, without the bonus of the centres
    among the last n - 1 steps and of their spread, so about 2n / T of every rollout gets almost no
    curiosity, by position rather than novelty (curiofly 0.1's behaviour). Needs carry_over."""
    feature_channels: int = ranged(8, "[1, inf)")
    """Output channels of the encoder's convolution (kernel 2, stride 2): φ has channels x n/2 features."""
    hidden: int = ranged(256, "[1, inf)")
    """Width of the hidden layer of the inverse and of the forward model."""
    buffer_size: int = ranged(65536, "[1, inf)")
    """FIFO capacity of the segment buffer, in segments."""
    train_every: int = ranged(2, "[1, inf)")
    """Train when the PPO update number (0-based) is a multiple of this. The authors meant 4, but a
    counter advanced twice per update made it every 2: default 2, as ran [choice]."""
    train_steps: int = ranged(100, "[0, inf)")
    """Adam steps per scheduled training, for each of the 2K networks."""
    batch_size: int = ranged(512, "[1, inf)")
    """Minibatch size, drawn uniformly with replacement, independently for each of the K members (member
    k of A and member k of B share theirs: they read the same stored segments)."""
    background_training: Literal["off", "exact", "overlap"] = "overlap"
    """Where a scheduled training runs. 'off': inside update(), on the run loop's thread. 'exact': in a
    background thread that update() starts; the next bonus waits for it, so every number equals 'off'
    (the training overlaps only PPO's update and the next rollout). 'overlap': the training has until
    the bonus of the block ``train_every`` updates later to finish; the blocks in between are scored by
    a copy of the networks from before it, and their segments join the buffer when it ends (the
    training's data is the same as in 'off'). With train_every = 2 every other block is thus scored
    by networks one training older; with train_every = 1 it equals 'exact'. On a 2-core CPU with one
    torch thread each, 'overlap' runs the whole training beside the run loop (the measured rates of the
    three modes: docs/performance.md, "Figures by setting"). The train_* metrics
    of a training arrive with the next update() ('exact') or the next training's update() ('overlap').
    (A config.json of an older run may hold false / true here: read as 'off' / 'exact'.)"""
    learning_rate: float = ranged(1e-4, "(0, inf)")
    """Adam learning rate."""
    grad_clip: float = ranged(40.0, "(0, inf)")
    """Global-norm gradient clip, applied to each network separately."""
    round_decimals: int | None = ranged(2, "[0, 6]")
    """Round positions and orientations of the curiosity state to this many decimals (the authors' 2),
    for both the bonus and training; None disables."""
    compute_dtype: ComputeDtype = "auto"
    """Matmul precision of the inverse/forward/reward networks: 'float32'; 'bfloat16' autocast (the
    convolutions and reconstruction terms that touch raw positions, and all losses, stay float32);
    'auto' = bfloat16 on a CPU with native bfloat16 (AMX / AVX512-BF16), else float32. Bonuses stay
    within 1e-4 (relative) of float32; the speed-up: docs/performance.md, "Figures by setting"."""
    inference_chunk: int = ranged(512, "[1, inf)")
    """Segments per forward pass when computing the bonus of a block (bounds temporary memory)."""
    state_indices: tuple[int, ...] = ranged(HCM_STATE_INDICES, "[0, inf)")
    """Observation entries of the curiosity state; the first three must be the position (for F_WP)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.segment_length % 2:
            raise ValueError(f"HCMConfig.segment_length must be even, got {self.segment_length!r}")
        _check_choice(self, "bonus_form", ("paper", "code"))
        _check_choice(self, "ensemble_average", ("all", "first"))
        _check_choice(self, "reward_segment", ("paper", "code"))
        if isinstance(self.background_training, bool):  # config.json of runs before the modes existed
            object.__setattr__(self, "background_training", "exact" if self.background_training else "off")
        _check_choice(self, "background_training", ("off", "exact", "overlap"))
        idx = self.state_indices
        if len(idx) < 3 or len(set(idx)) != len(idx):
            raise ValueError(
                f"HCMConfig.state_indices must be >= 3 distinct non-negative ints, got {self.state_indices!r}"
            )
        if self.complete_bonus and not self.carry_over:
            raise ValueError(
                "HCMConfig.complete_bonus needs carry_over (the held-over steps' future "
                "centres need the previous rollout's steps); set complete_bonus=False"
            )
        _check_choice(self, "compute_dtype", ("float32", "bfloat16", "auto"))

    @property
    def window(self) -> int:
        """Steps a centre needs: n before it and n from it on (2n)."""
        return 2 * self.segment_length

    @property
    def lookahead(self) -> int:
        """Steps after step t that must be seen before r_int,t is complete: 2n - 2 with complete_bonus
        (the last centre whose spread reaches t is t + n - 1; its window ends at t + 2n - 2), else 0."""
        return 2 * self.segment_length - 2 if self.complete_bonus else 0

    @property
    def carry_length(self) -> int:
        """Steps of each copy kept for the next rollout, with carry_over: 2n - 1 for the windows of the
        centres among the last n - 1 steps, plus the lookahead; else 0."""
        return 2 * self.segment_length - 1 + self.lookahead if self.carry_over else 0

    @property
    def reward_offset(self) -> int:
        """Index of Γ's first step within the 2n-step window (window index n is the centre t)."""
        n = self.segment_length
        return n if self.reward_segment == "paper" else n // 2

    @property
    def state_dim(self) -> int:
        """Numbers per step of the curiosity state (12 by default)."""
        return len(self.state_indices)
