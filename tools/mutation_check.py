#!/usr/bin/env python3
"""Mutation check: apply deliberate one-line bugs to a copy of the repository and run the tests.

Every mutation in `MUTATIONS` names a file, an exact fragment of its source, the fragment's
replacement and the tests that should notice. For each one the script copies the repository (the
files git knows, tracked or untracked-but-not-ignored) to a temporary folder once, writes the mutated
file, runs ``pytest -x -q`` there on the mutation's tests (or with ``--full`` on the whole default
suite, reordered so that the mapped tests run first: the same tests, a faster stop), restores the file
and records whether the tests failed and which test failed first.

A fragment that no longer occurs in its file is reported as ``stale`` (and one that occurs more than
once as ``ambiguous``): the table must follow the code, so both count as failures, like a survivor.

    python tools/mutation_check.py --list
    python tools/mutation_check.py                      # every mutation, on its mapped tests
    python tools/mutation_check.py --full               # every mutation, on the default suite
    python tools/mutation_check.py --only ppo-entropy-sign --only hcm-kappa-squared

Exit status: 0 when every mutation was caught; 1 when one survived or is stale/ambiguous; 2 when the
unmutated tests already fail (the baseline) or the arguments are wrong.

Run it before calling a change to the algorithms done, and add a mutation for each new behaviour
that a one-line slip could break silently.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INNER_ENV = "CURIOFLY_MUTATION_RUN"
"""Set in the environment of the test runs, so the suite's own smoke test of this script skips itself."""


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str  # relative to the repository root
    original: str  # exact fragment, must occur exactly once in the file
    replacement: str
    description: str
    tests: tuple[str, ...]  # pytest node ids / paths for the quick run


TRAINER = "curiofly/train/trainer.py"
GAE = "curiofly/algos/gae.py"
PPO = "curiofly/algos/ppo.py"
HCM = "curiofly/curiosity/hcm.py"
SEGMENTS = "curiofly/curiosity/segments.py"
T_ADV = "tests/train/test_trainer_advantages.py"
T_PPO = "tests/algos/test_ppo.py"
T_GAE = "tests/algos/test_gae.py"
T_HCM_REF = "tests/curiosity/test_hcm_reference.py"
T_HCM = "tests/curiosity/test_hcm.py"
T_CLI = "tests/cli/test_cli_errors.py"
T_HOLD = "tests/train/test_hold_over.py"
T_HCM_COMPLETE = "tests/curiosity/test_hcm_complete.py"
T_DISTILL = "tests/test_distill.py"
T_RETRY = "tests/train/test_start_retry.py"

MUTATIONS: tuple[Mutation, ...] = (
    # ---- the run loop's call into GAE
    Mutation(
        "trainer-no-termination-cut",
        TRAINER,
        "rewards, values, next_values, buf.terminated, buf.truncated, p.gamma, p.gae_lambda",
        "rewards, values, next_values, buf.terminated & False, buf.truncated, p.gamma, p.gae_lambda",
        "the trainer drops (1 - terminated): crashes and successes bootstrap",
        (T_ADV,),
    ),
    Mutation(
        "trainer-truncated-as-terminated",
        TRAINER,
        "rewards, values, next_values, buf.terminated, buf.truncated, p.gamma, p.gae_lambda",
        "rewards, values, next_values, buf.terminated | buf.truncated, buf.truncated, p.gamma, p.gae_lambda",
        "the trainer passes time limits as terminations: no bootstrap at truncation",
        (T_ADV,),
    ),
    Mutation(
        "trainer-gamma-lambda-swapped",
        TRAINER,
        "buf.terminated, buf.truncated, p.gamma, p.gae_lambda",
        "buf.terminated, buf.truncated, p.gae_lambda, p.gamma",
        "gamma and lambda swapped in the call into GAE",
        (T_ADV,),
    ),
    Mutation(
        "trainer-drops-r-int",
        TRAINER,
        "r_int = rewards_int if rewards_int is not None else torch.zeros_like(buf.rewards)",
        "r_int = torch.zeros_like(buf.rewards)",
        "the curiosity head learns from zeros, r_int never reaches the advantages",
        (T_ADV,),
    ),
    Mutation(
        "learn-ignores-r-int",
        TRAINER,
        "batch = self._advantages(r_int, trained, held=self._held)",
        "batch = self._advantages(None, trained, held=self._held)",
        "learn() computes r_int but does not pass it on",
        (T_ADV,),
    ),
    Mutation(
        "trainer-bootstraps-from-the-reset-obs",
        TRAINER,
        "torch.where(done.unsqueeze(-1), final, buf.next_obs, out=buf.next_obs)",
        "pass",
        "a truncation bootstraps from V(next episode's first obs), not V(final obs)",
        (T_ADV,),
    ),
    Mutation(
        "gae-no-terminal-cut",
        GAE,
        "deltas = rewards + gamma * next_values * (1.0 - _float_mask(terminated, rewards)) - values",
        "deltas = rewards + gamma * next_values - values",
        "GAE bootstraps through terminations",
        (T_GAE,),
    ),
    Mutation(
        "gae-recursion-crosses-truncation",
        GAE,
        "decay = (gamma * lam) * (1.0 - _float_mask(terminated | truncated, rewards))",
        "decay = (gamma * lam) * (1.0 - _float_mask(terminated, rewards))",
        "GAE's recursion runs from a truncated episode into the next one",
        (T_GAE,),
    ),
    Mutation(
        "normaliser-updated-before-the-batch",
        TRAINER,
        "batch = self._advantages(r_int, trained, held=self._held)",
        "self.obs_rms.update(self.obs_features(new.obs)); "
        "batch = self._advantages(r_int, trained, held=self._held)",
        "the batch is normalised with statistics that already include the rollout",
        (T_ADV,),
    ),
    Mutation(
        "normaliser-never-updated",
        TRAINER,
        "self.obs_rms.update(self.obs_features(new.obs))",
        "pass",
        "the observation normaliser never absorbs a rollout",
        (T_ADV,),
    ),
    # ---- the PPO update's settings
    Mutation(
        "ppo-entropy-sign",
        PPO,
        "loss = policy_loss - cfg.ent_coef * entropy + cfg.vf_coef * value_losses.sum()",
        "loss = policy_loss + cfg.ent_coef * entropy + cfg.vf_coef * value_losses.sum()",
        "the entropy bonus becomes a cost",
        (T_PPO,),
    ),
    Mutation(
        "ppo-vf-coef-ignored",
        PPO,
        "loss = policy_loss - cfg.ent_coef * entropy + cfg.vf_coef * value_losses.sum()",
        "loss = policy_loss - cfg.ent_coef * entropy + value_losses.sum()",
        "the value-loss coefficient is not used",
        (T_PPO,),
    ),
    Mutation(
        "ppo-ignores-clip-eps",
        PPO,
        "policy_loss = clipped_surrogate(logp, mb.logp_old, mb.advantages, cfg.clip_eps)",
        "policy_loss = clipped_surrogate(logp, mb.logp_old, mb.advantages, 0.2)",
        "the surrogate clips at 0.2 whatever clip_eps says",
        (T_PPO,),
    ),
    Mutation(
        "ppo-no-advantage-centring",
        PPO,
        "adv = (adv - adv.mean()) / (adv.std() + 1e-8)",
        "adv = adv / (adv.std() + 1e-8)",
        "advantages scaled but not centred",
        (T_PPO,),
    ),
    Mutation(
        "ppo-lr-anneal-off-by-one",
        TRAINER,
        "left = 1.0 - self.iteration / self.cfg.num_iterations",
        "left = 1.0 - (self.iteration + 1) / self.cfg.num_iterations",
        "learning-rate annealing one iteration ahead (the first update already decayed)",
        (T_ADV,),
    ),
    Mutation(
        "ppo-lr-anneal-one-base-rate",
        PPO,
        "zip(self.optimizers, (self.cfg.lr, self.cfg.lr_int), strict=False)",
        "zip(self.optimizers, (self.cfg.lr, self.cfg.lr), strict=False)",
        "annealing sets the curiosity head's Adam from the policy's rate",
        (T_PPO, T_ADV),
    ),
    Mutation(
        "ppo-lr-anneal-from-no-hold",
        TRAINER,
        "self.ppo.set_learning_rate(min(1.0, left / (1.0 - self.algo.ppo.anneal_lr_from)))",
        "self.ppo.set_learning_rate(left / (1.0 - self.algo.ppo.anneal_lr_from))",
        "anneal_lr_from scales the rates above their configured values before the decay starts",
        (T_ADV,),
    ),
    Mutation(
        "ppo-late-minibatch-one-update-early",
        TRAINER,
        "self.iteration * self.cfg.iteration_env_steps >= p.late_minibatch_from_step",
        "(self.iteration + 1) * self.cfg.iteration_env_steps >= p.late_minibatch_from_step",
        "the late minibatch size starts one update before late_minibatch_from_step",
        (T_ADV,),
    ),
    Mutation(
        "ppo-split-ignores-the-late-minibatch",
        PPO,
        "totals, count = self.split.run(pack_batch(batch), plan, mb_size, generator)",
        "totals, count = self.split.run(pack_batch(batch), plan, cfg.minibatch_size, generator)",
        "the two-thread update keeps minibatch_size after the late switch",
        (T_ADV,),
    ),
    Mutation(
        "ppo-global-clip-is-per-tensor",
        PPO,
        'if cfg.grad_clip == "per-tensor":',
        'if cfg.grad_clip != "none":',
        "grad_clip='global' clips each tensor instead",
        (T_PPO,),
    ),
    Mutation(
        "ppo-anneal-ignores-the-flag",
        TRAINER,
        "if self.algo.ppo.anneal_lr:",
        "if True:",
        "the learning rates decay even with anneal_lr off (the paper: constant)",
        (T_ADV,),
    ),
    Mutation(
        "ppo-adaptive-lr-inverted",
        PPO,
        "if approx_kl > 2.0 * target:",
        "if approx_kl < 2.0 * target:",
        "desired_kl's schedule lowers the rate when the policy has barely moved",
        (T_PPO,),
    ),
    Mutation(
        "ppo-adaptive-lr-unbounded",
        PPO,
        "min(max(lr, low), high)",
        "lr",
        "desired_kl's schedule lets the rate leave [1e-5, 1e-2]",
        (T_PPO,),
    ),
    # ---- HCM's configuration reaching its computation
    Mutation(
        "hcm-kappa-squared",
        HCM,
        "spread_kernel(cfg.segment_length, cfg.kappa, cfg.spread_divide_by_n)",
        "spread_kernel(cfg.segment_length, cfg.kappa**2, cfg.spread_divide_by_n)",
        "the spread decays with kappa^2",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-drops-1-over-n",
        HCM,
        "spread_kernel(cfg.segment_length, cfg.kappa, cfg.spread_divide_by_n)",
        "spread_kernel(cfg.segment_length, cfg.kappa, False)",
        "the spread's 1/n is dropped whatever the flag says",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-beta-swapped-in-training",
        HCM,
        "return ((1.0 - beta) * losses.inverse + beta * losses.forward).mean(1).sum()",
        "return (beta * losses.inverse + (1.0 - beta) * losses.forward).mean(1).sum()",
        "the sub-modules train on beta L_I + (1 - beta) L_F",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-beta-swapped-in-bonus",
        HCM,
        "return (1.0 - beta) * losses.inverse + beta * losses.forward",
        "return beta * losses.inverse + (1.0 - beta) * losses.forward",
        "the paper's bonus weights L_I by beta",
        (T_HCM,),
    ),
    Mutation(
        "hcm-truncation-not-an-end",
        HCM,
        "ends = block.terminated | block.truncated",
        "ends = block.terminated",
        "segments run across time-limit resets",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-centre-off-by-one",
        HCM,
        "centre[start[lo:hi] + n, copies[lo:hi]] = bonus.total",
        "centre[start[lo:hi] + n - 1, copies[lo:hi]] = bonus.total",
        "a window's bonus lands one step before its centre",
        (T_HCM_REF,),
    ),
    Mutation(
        "segments-end-on-second-last-row",
        SEGMENTS,
        "ok &= (ends[2 * n - 1 : 2 * n - 1 + count] - ends[:count]) == 0",
        "ok &= (ends[2 * n - 2 : 2 * n - 2 + count] - ends[:count]) == 0",
        "a window with an episode end on its second-last row counts as valid",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-clips-only-sub-module-a",
        HCM,
        "return self._clip(losses, params)",
        'return self._clip(losses, params if kind == "a" else [])',
        "sub-module B's gradients are never clipped",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-fixed-batch-size",
        HCM,
        "slots = self.buffer.sample_slots((cfg.ensemble_size, cfg.batch_size), self.generator)",
        "slots = self.buffer.sample_slots((cfg.ensemble_size, 512), self.generator)",
        "HCM's minibatches ignore batch_size",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-kind-b-encodes-with-a",
        "curiofly/curiosity/hcm_nets.py",
        "conv = self._conv(back, self._encoder_b(back.shape[-1]))",
        "conv = self._conv(back, self._encoder_a(back.shape[-1]))",
        "B's losses on their own (the training's) encode ζ_back with A's encoder",
        ("tests/curiosity/test_hcm_networks.py",),
    ),
    Mutation(
        "hcm-split-clips-by-the-other-kind",
        HCM,
        'future = worker.submit(self._kind_step, "a", back, fwd, params["a"])',
        'future = worker.submit(self._kind_step, "a", back, fwd, params["b"])',
        "on two threads, A's step clips B's gradients (and A's are never clipped)",
        (T_HCM,),
    ),
    Mutation(
        "hcm-training-reuses-the-minibatch",
        HCM,
        "batch = self._minibatch() if more else None  # the draws do not depend on the weights",
        "batch = batch if more else None",
        "every step trains on the first minibatch",
        (T_HCM_REF,),
    ),
    Mutation(
        "hcm-split-while-the-loop-computes",
        HCM,
        "worker = self._kind_worker if self._core_lent.is_set() else None",
        "worker = self._kind_worker",
        "the worker takes the run loop's core while the loop computes (a background training's split "
        "ignores lend_caller_core)",
        (T_HCM,),
    ),
    Mutation(
        "background-never-lends-the-loop-core",
        "curiofly/curiosity/background.py",
        "self.inner.lend_caller_core(True)  # the training may use this thread's core while it waits",
        "self.inner.lend_caller_core(False)",
        "a background training never gets the run loop's core while the loop waits for it",
        ("tests/curiosity/test_background.py",),
    ),
    # ---- the env contract and the motor layer
    Mutation(
        "motor-noise-without-u",
        "curiofly/envs/motor_layer.py",
        "thrust = (filtered * filtered + u * noise).clamp(0.0, 1.0)",
        "thrust = (filtered * filtered + noise).clamp(0.0, 1.0)",
        "SPEC §2's motor noise is not multiplied by u",
        ("tests/envs/test_motor_layer.py",),
    ),
    Mutation(
        "env-truncated-with-terminated",
        "curiofly/envs/core.py",
        "trunc = (step >= cfg.time_limit) & ~term",
        "trunc = step >= cfg.time_limit",
        "a crash on the time-limit step is terminated and truncated together",
        ("tests/envs/test_termination.py",),
    ),
    Mutation(
        "env-repeat-keeps-last-reward",
        "curiofly/envs/core.py",
        "reward = reward + torch.where(alive, r, zero)",
        "reward = torch.where(alive, r, reward)",
        "with action_repeat only the last sub-step's reward is returned",
        ("tests/envs/test_batched_env.py::test_action_repeat_reward_is_the_sum_of_the_sub_steps",),
    ),
    # ---- evaluation
    Mutation(
        "eval-swaps-success-crash",
        "curiofly/train/evaluate.py",
        '_RATES = {"success": "success_rate", "crashed": "crash_rate",',
        '_RATES = {"success": "crash_rate", "crashed": "success_rate",',
        "success_rate and crash_rate swapped in the evaluation summary",
        ("tests/train/test_logging.py::test_evaluate_policy_rates_count_each_outcome_where_it_happened",),
    ),
    Mutation(
        "eval-timeout-from-terminated",
        "curiofly/train/evaluate.py",
        "trunc = truncated[idx].tolist()",
        "trunc = terminated[idx].tolist()",
        "the timeout rate counts terminations",
        ("tests/train/test_logging.py",),
    ),
    # ---- error paths
    Mutation(
        "resume-without-checkpoint-unchecked",
        "curiofly/train/runner.py",
        "    if not checkpoint_paths(run_dir):\n",
        "    if False:\n",
        "resume of a run killed before its first checkpoint fails instead of starting it over",
        (f"{T_CLI}::test_resume_without_a_checkpoint_starts_the_run_over",),
    ),
    Mutation(
        "ppo-update-finiteness-unchecked",
        PPO,
        "        if not all(map(math.isfinite, watched)):\n",
        "        if False:\n",
        "a NaN loss or parameter trains on and is checkpointed",
        (
            "tests/train/test_faults.py::test_a_non_finite_update_stops_the_run_and_keeps_the_last_good_checkpoint",
        ),
    ),
    Mutation(
        "resume-no-env-state",
        TRAINER,
        '            "env": env_state(self.env),\n',
        '            "env": None,\n',
        "a resumed run restarts the env's episodes and diverges from its uninterrupted twin",
        ("tests/train/test_resume_kill.py::test_ppo_hcm_killed_in_a_rollout",),
    ),
    Mutation(
        "resume-head-mismatch-unchecked",
        TRAINER,
        'if state["num_value_heads"] != self.num_value_heads:',
        "if False:",
        "resume with another --algo is not named as a value-head mismatch",
        (f"{T_CLI}::test_loading_a_checkpoint_with_other_value_heads_names_the_mismatch",),
    ),
    Mutation(
        "checkpoint-format-unchecked",
        "curiofly/train/checkpoint.py",
        'if state.get("format") != FORMAT_VERSION:',
        "if False:",
        "a checkpoint of another format is loaded as if it were this one",
        (f"{T_CLI}::test_resume_from_a_checkpoint_of_another_format",),
    ),
    Mutation(
        "validate-physics-always-0",
        "curiofly/validate/physics.py",
        "return 0 if passed else 1",
        "return 0",
        "`curiofly validate physics` exits 0 when a check fails",
        (f"{T_CLI}::test_validate_physics_exit_status_follows_the_checks",),
    ),
    # ---- HCM's complete bonus and the run loop's hold-over
    Mutation(
        "hold-over-trains-on-the-early-answer",
        TRAINER,
        "r_int = self.curiosity.intrinsic_reward(block)[-t:]",
        "r_int = self.curiosity.intrinsic_reward(block)[:t]",
        "PPO's steps get the r_int of steps L earlier",
        (T_HOLD,),
    ),
    Mutation(
        "hold-over-never-holds",
        TRAINER,
        "self._held = self.lookahead",
        "self._held = 0",
        "the held-over steps are overwritten: the trained windows skip L steps per update",
        (T_HOLD,),
    ),
    Mutation(
        "hcm-complete-bonus-one-step-late",
        HCM,
        "first = cfg.carry_length - self.lookahead",
        "first = cfg.carry_length - self.lookahead + 1",
        "HCM returns r_int one step off the steps the run loop trains on",
        (T_HCM_COMPLETE,),
    ),
    Mutation(
        "hcm-rescores-carried-centres",
        HCM,
        "            valid[:scored] = False",
        "            valid[:0] = False",
        "centres of the carry are scored again: their bonus counts twice and the buffer stores them twice",
        (T_HCM_COMPLETE,),
    ),
    Mutation(
        "trainer-reward-scale-ignored",
        TRAINER,
        "            rewards = rewards * p.reward_scale",
        "            rewards = rewards * 1.0",
        "--ppo.reward-scale does nothing: value targets and advantages keep the raw reward scale",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "trainer-log-std-cap-ignored",
        TRAINER,
        "            self.model.log_std.data.clamp_(max=cap)",
        "            self.model.log_std.data.clamp_(max=cap + 10.0)",
        "--net.log-std-max does not bind: a learned sigma grows past its cap",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "hcm-reward-segment-unscaled",
        HCM,
        "            gamma = gamma * cfg.reward_segment_scale",
        "            gamma = gamma * 1.0",
        "--hcm.reward-segment-scale does nothing: Γ keeps the raw r_ext and HCM's bonus grows with it",
        (T_HCM,),
    ),
    Mutation(
        "runner-wall-budget-ignored",
        "curiofly/train/runner.py",
        "    return cfg.max_wall_s > 0 and agent.elapsed_s >= cfg.max_wall_s",
        "    return cfg.max_wall_s < 0 and agent.elapsed_s >= cfg.max_wall_s",
        "--max-wall-s never stops the run: a wall-clock arm trains to total_steps",
        ("tests/train/test_run.py",),
    ),
    Mutation(
        "goal-frame-across-sign",
        "curiofly/nets/obs_features.py",
        "    across = dy * ux.unsqueeze(-1) - dx * uy.unsqueeze(-1)  # (..., M)",
        "    across = dy * ux.unsqueeze(-1) + dx * uy.unsqueeze(-1)  # (..., M)",
        "goal-frame features: an obstacle's offset across the line to the goal has a wrong term",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "goal-frame-velocity-transposed",
        "curiofly/nets/obs_features.py",
        '    vel = (rot @ obs[..., OBS_INDEX["lin_vel_body"]].unsqueeze(-1)).squeeze(-1)  # (..., 3)',
        '    vel = (rot.transpose(-1, -2) @ obs[..., OBS_INDEX["lin_vel_body"]].unsqueeze(-1)).squeeze(-1)',
        "goal-frame features: the velocity rotated the wrong way (goal frame to body instead of back)",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "eval-policy-without-features",
        "curiofly/train/evaluate.py",
        "        return model.executed(model.action_mean(rms.normalize(features(obs.to(torch.float32)))))",
        "        return model.executed(model.action_mean(rms.normalize(obs.to(torch.float32))))",
        "curiofly eval feeds a goal-frame policy the bare observation",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "nearest-first-ties-both-ways",
        "curiofly/nets/obs_features.py",
        "    tied = (dist.unsqueeze(-1) == dist.unsqueeze(-2)).to(obs.dtype) * before",
        "    tied = (dist.unsqueeze(-1) == dist.unsqueeze(-2)).to(obs.dtype)",
        "obstacles nearest first: tied slots both count each other as nearer, two ranks collide",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "nearest-first-permutation-transposed",
        "curiofly/nets/obs_features.py",
        "    slots = to_rank.transpose(-1, -2) @ slots  # (..., M, 3): row r is the slot of rank r",
        "    slots = to_rank @ slots  # (..., M, 3)",
        "obstacles nearest first: the inverse permutation (slot j gets the triplet of rank j)",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "collision-course-behind-counts",
        "curiofly/nets/obs_features.py",
        "    t = ((offsets * vel).sum(-1) / speed_sq).clamp(0.0, COLLISION_HORIZON)  # (..., M)",
        "    t = ((offsets * vel).sum(-1).abs() / speed_sq).clamp(0.0, COLLISION_HORIZON)  # (..., M)",
        "collision-course features: an obstacle behind the vehicle is predicted ahead of it",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "range-features-behind-counts",
        "curiofly/nets/obs_features.py",
        "    dist = torch.where((gap > 0.0) & (t > 0.0), entry, RANGE_MAX).amin(-2).clamp(0.0, RANGE_MAX)",
        "    dist = torch.where(gap > 0.0, entry, RANGE_MAX).amin(-2).clamp(0.0, RANGE_MAX)",
        "range features: an obstacle behind the vehicle blocks the ray pointing away from it",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "range-features-exit-not-entry",
        "curiofly/nets/obs_features.py",
        "    entry = t - gap.clamp_min(0.0).sqrt()  # where the ray enters the circle",
        "    entry = t + gap.clamp_min(0.0).sqrt()",
        "range features: a ray reads where it leaves an obstacle's circle, not where it enters",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "range-features-rays-clockwise",
        "curiofly/nets/obs_features.py",
        "    directions = torch.stack((torch.cos(angle), torch.sin(angle)))  # (2, R)",
        "    directions = torch.stack((torch.cos(angle), -torch.sin(angle)))",
        "range features: the rays run clockwise, so ray 1 looks right where it should look left",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "c-range-features-exit-not-entry",
        "curiofly/export/c_format.py",
        "            else if (miss_sq < {hit_sq} && t > 0.0) d = t - sqrt({hit_sq} - miss_sq);",
        "            else if (miss_sq < {hit_sq} && t > 0.0) d = t + sqrt({hit_sq} - miss_sq);",
        "the C export's range features read where a ray leaves an obstacle's circle",
        ("tests/export/test_formats.py",),
    ),
    Mutation(
        "range-features-empty-slots-block",
        "curiofly/nets/obs_features.py",
        "    inside = ((centre_sq < RANGE_HIT_RADIUS**2) & present).any(-2)",
        "    inside = (centre_sq < RANGE_HIT_RADIUS**2).any(-2)",
        "range features: Hover's empty obstacle slots read as an obstacle touching the vehicle",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "range-features-in-float32",
        "curiofly/nets/obs_features.py",
        "    out_dtype, obs = obs.dtype, obs.to(RANGE_DTYPE)  # float64 inside (`RANGE_DTYPE`)",
        "    out_dtype = obs.dtype",
        "range features computed in float32: a grazing ray's proximity moves by 1e-5 and the exports fail",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "c-range-features-in-float",
        "curiofly/export/c_format.py",
        "    double r, ux, uy, fade, along[{MAX_OBSTACLES}], across[{MAX_OBSTACLES}];",
        "    float r, ux, uy, fade, along[{MAX_OBSTACLES}], across[{MAX_OBSTACLES}];",
        "the C export computes the range features' offsets in float, not double as PyTorch",
        ("tests/export/test_formats.py",),
    ),
    Mutation(
        "c-range-features-empty-slots-block",
        "curiofly/export/c_format.py",
        "            if (!(in[{_OB} + 3 * i + 2] > 0.0f)) continue; /* an empty slot (Hover's) */",
        "",
        "the C export's range features read Hover's empty obstacle slots as obstacles",
        ("tests/export/test_formats.py",),
    ),
    Mutation(
        "range-features-no-fade",
        "curiofly/nets/obs_features.py",
        "    fade = (radius / RANGE_FADE_RADIUS).clamp_max(1.0)  # (..., 1)",
        "    fade = torch.ones_like(radius)",
        "range features: no fade at the goal, where the rays' frame swings",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "across-speed-pays",
        "curiofly/envs/reward.py",
        "            r_prog = r_prog - w_across * (vel[:, :2] - towards.unsqueeze(-1) * unit).norm(dim=-1)",
        "            r_prog = r_prog + w_across * (vel[:, :2] - towards.unsqueeze(-1) * unit).norm(dim=-1)",
        "the across-speed term pays for flying sideways instead of costing it",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "checkpoint-choice-prefers-crashes",
        "tools/select_checkpoint.py",
        '    return max(rows, key=lambda r: (r["success_rate"], -r["crash_rate"], r["train_env_steps"]))',
        '    return max(rows, key=lambda r: (r["success_rate"], r["crash_rate"], r["train_env_steps"]))',
        "the checkpoint choice breaks a tie in success towards more crashes",
        ("tests/tools/test_select_checkpoint.py",),
    ),
    Mutation(
        "wall-term-one-sided",
        "curiofly/envs/reward.py",
        "        clearance = cfg.arena_half_width - pos[:, :2].abs()  # (N, 2) m to the wall on x and y",
        "        clearance = cfg.arena_half_width - pos[:, :2]  # (N, 2)",
        "the wall cost sees only the +x and +y walls (the clearance of a signed position)",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "yaw-radius-fades-from-zero",
        "curiofly/envs/reward.py",
        "        abs_yaw = abs_yaw * (2.0 - goal_dist / cfg.reward_yaw_radius).clamp(0.0, 1.0)",
        "        abs_yaw = abs_yaw * (1.0 - goal_dist / cfg.reward_yaw_radius).clamp(0.0, 1.0)",
        "the yaw costs fade from the goal itself to R, not from R to 2 R",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "preset-task-gamma-ignored",
        "curiofly/train/presets.py",
        "    gamma = dict(p.task_gamma).get(task)",
        "    gamma = None",
        "a preset's per-task discount (Hover's 0.995 in --preset fast) is ignored",
        ("tests/train/test_fast_preset.py",),
    ),
    Mutation(
        "crash-rate-over-all-episodes",
        "curiofly/storage/episode_stats.py",
        "(code.unsqueeze(-1) == codes) & done.unsqueeze(-1)",
        "(code.unsqueeze(-1) == codes)",
        "episode/crash_<reason> counts steps whose episode did not end",
        ("tests/train/test_logging.py",),
    ),
    Mutation(
        "grid-results-only-cell-retrains",
        "curiofly/grid/cell.py",
        '        if iteration and _budget_reached(cell, iteration) and (run / "summary.txt").exists():',
        "        if False and iteration and _budget_reached(cell, iteration):",
        "a finished cell whose checkpoints were deleted is trained again",
        ("tests/grid/test_grid_runs.py",),
    ),
    Mutation(
        "sac-wall-budget-checked-per-window-only",
        "curiofly/algos/sac.py",
        "        if time.perf_counter() - t0 >= time_left_s:",
        "        if False:",
        "SAC overshoots a wall-clock budget by up to a whole window (minutes at SB3's rate)",
        ("tests/algos/test_sac.py",),
    ),
    Mutation(
        "tanh-form-half-argument",
        "curiofly/nets/tanh.py",
        "    return torch.sigmoid(x * 2.0).mul(2.0).sub(1.0)",
        "    return torch.sigmoid(x).mul(2.0).sub(1.0)",
        "the hidden layers' tanh computed as 2 sigmoid(x) - 1 (= tanh(x / 2)) for large tensors",
        ("tests/nets/test_tanh.py",),
    ),
    Mutation(
        "tanh-inplace-offset",
        "curiofly/nets/tanh.py",
        "    return x.mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)",
        "    return x.mul_(2.0).sigmoid_().mul_(2.0).sub_(0.5)",
        "the in-place tanh of the fused PPO step is shifted by +0.5",
        ("tests/nets/test_tanh.py", "tests/algos/test_ppo_fused.py"),
    ),
    Mutation(
        "env-state-keeps-its-own-pool-size",
        "curiofly/envs/batched.py",
        '        self.pool_size = int(state["pool_size"])',
        "        pass",
        "an env state saved with another pool size is refilled on this env's schedule (a resume diverges)",
        ("tests/envs/test_batched_env.py",),
    ),
    Mutation(
        "eval-env-takes-the-training-pool",
        "curiofly/train/evaluate.py",
        "compile=False, pool_size=DEFAULT_POOL_SIZE)",
        "compile=False)",
        "evaluation draws its episodes from the training pool size: a seed's episodes change",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "fast-preset-without-collision-features",
        "curiofly/train/presets.py",
        "    net=NetConfig(learn_log_std=True, log_std_init=-1.0, collision_features=True, "
        'obstacle_order="shuffle"),',
        '    net=NetConfig(learn_log_std=True, log_std_init=-1.0, obstacle_order="shuffle"),',
        "--preset fast loses its collision-course features",
        ("tests/train/test_fast_preset.py", "tests/grid/test_spec.py"),
    ),
    Mutation(
        "fast-preset-without-obstacle-shuffle",
        "curiofly/train/presets.py",
        "    net=NetConfig(learn_log_std=True, log_std_init=-1.0, collision_features=True, "
        'obstacle_order="shuffle"),',
        "    net=NetConfig(learn_log_std=True, log_std_init=-1.0, collision_features=True),",
        "--preset fast trains on the obstacles in the task's order",
        ("tests/train/test_fast_preset.py", "tests/grid/test_spec.py"),
    ),
    Mutation(
        "fast-preset-without-wall-cost",
        "curiofly/train/presets.py",
        "        **_FAST_SHAPING, reward_near_weight=2.0, reward_takeoff_weight=50.0, reward_wall_weight=1.0",
        "        **_FAST_SHAPING, reward_near_weight=2.0, reward_takeoff_weight=50.0",
        "--preset fast loses its cost of nearing the walls",
        ("tests/train/test_fast_preset.py", "tests/grid/test_spec.py"),
    ),
    Mutation(
        "grid-unset-ignored",
        "curiofly/grid/spec.py",
        "        overrides[key] = None",
        "        pass",
        "a grid spec's unset paths keep the preset's value instead of None",
        ("tests/grid/test_spec.py",),
    ),
    Mutation(
        "proximal-clip-keeps-the-behaviour-logp",
        "curiofly/train/trainer.py",
        "        logp[:rows] = proximal\n",
        "",
        "--ppo.proximal-clip weights the held-over steps but keeps their ratio to the behaviour policy",
        ("tests/train/test_trainer_advantages.py",),
    ),
    Mutation(
        "advantage-weights-ignored",
        "curiofly/algos/ppo.py",
        "            adv = adv * batch.weights",
        "            adv = adv",
        "the held-over steps' importance weights never reach the surrogate",
        ("tests/algos/test_ppo.py",),
    ),
    Mutation(
        "value-chunks-in-reverse",
        "curiofly/train/trainer.py",
        "[self.model.values(x) for x in both_n.split(VALUE_CHUNK_ROWS)]",
        "[self.model.values(x) for x in both_n.split(VALUE_CHUNK_ROWS)][::-1]",
        "the chunked value pass concatenates its chunks out of order",
        ("tests/train/test_trainer_advantages.py",),
    ),
    Mutation(
        "keep-heap-does-nothing",
        "curiofly/runtime.py",
        "return blocks and mallopt(_M_TRIM_THRESHOLD, _HEAP_TRIM_LIMIT) == 1",
        "return True",
        "keep_heap reports success but leaves glibc's trimming on",
        ("tests/test_runtime.py",),
    ),
    Mutation(
        "tanh-squash-sends-the-raw-draw",
        "curiofly/train/trainer.py",
        "self.env.step(model.executed(actions))",
        "self.env.step(actions)",
        "--net.action-squash tanh: the env still receives the unsquashed draw in training",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "tanh-squash-stores-the-command",
        "curiofly/train/trainer.py",
        "                actions = model.action_mean(obs_n).add_(scaled[t])  # (N, A)",
        "                actions = model.executed(model.action_mean(obs_n).add_(scaled[t]))  # (N, A)",
        "the buffer keeps tanh of the draw, so PPO's log-density is of the wrong variable",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "tanh-squash-eval-flies-the-mean",
        "curiofly/train/evaluate.py",
        "return model.executed(model.action_mean(rms.normalize(features(obs.to(torch.float32)))))",
        "return model.action_mean(rms.normalize(features(obs.to(torch.float32))))",
        "curiofly eval flies a tanh-trained policy's clipped mean, not the command it trained with",
        ("tests/train/test_trainer.py",),
    ),
    Mutation(
        "tanh-squash-export-clips",
        "curiofly/export/deployable.py",
        'return torch.tanh(mean) if self.squash == "tanh" else torch.clamp(mean, -1.0, 1.0)',
        "return torch.clamp(mean, -1.0, 1.0)",
        "a tanh-trained policy is exported with the clip (another controller than the one evaluated)",
        ("tests/export/test_formats.py",),
    ),
    Mutation(
        "tanh-squash-c-clips",
        "curiofly/export/c_format.py",
        'final = "tanhf(s)" if policy.squash == "tanh" else "clampf(s, -1.0f, 1.0f)"',
        'final = "clampf(s, -1.0f, 1.0f)"',
        "the C export of a tanh-trained policy clips its mean",
        ("tests/export/test_formats.py",),
    ),
    Mutation(
        "takeoff-min-form-pays-the-mean",
        "curiofly/envs/reward.py",
        'throttle = command.amin(-1) if cfg.reward_takeoff_form == "min" else command.mean(-1)',
        "throttle = command.mean(-1)",
        "--l2fc.reward-takeoff-form min pays the mean motor command (the flag does nothing)",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "overspeed-costs-below-the-limit",
        "curiofly/envs/reward.py",
        "overspeed = (vel[:, :2].norm(dim=-1) - cfg.reward_speed_limit).clamp(min=0.0)",
        "overspeed = vel[:, :2].norm(dim=-1) - cfg.reward_speed_limit",
        "the overspeed cost pays for flying slower than the limit",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "near-goal-fade-unclamped",
        "curiofly/envs/reward.py",
        "        r_near = r_near * (goal_dist / obstacles.near_goal_radius).clamp(max=1.0)",
        "        r_near = r_near * (goal_dist / obstacles.near_goal_radius)",
        "the goal fade keeps growing past its radius: far obstacles cost more, not the same",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "near-goal-fade-never-applied",
        "curiofly/envs/reward.py",
        "and obstacles.near_goal_radius is not None:",
        "and False:",
        "the goal fade is never applied (the flag does nothing)",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "course-cost-when-receding",
        "curiofly/envs/reward.py",
        "    soon = (1.0 - t / horizon).clamp(max=1.0) * (t > 0)",
        "    soon = (1.0 - t / horizon).clamp(max=1.0)",
        "the course cost also charges flying away from an obstacle",
        ("tests/envs/test_reward.py",),
    ),
    Mutation(
        "turn-rate-sign",
        "curiofly/nets/obs_features.py",
        "    cross = vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]",
        "    cross = vel[..., 1] * acc[..., 0] - vel[..., 0] * acc[..., 1]",
        "turning collision path: a left turn is predicted as a right turn",
        ("tests/nets/test_obs_features.py",),
    ),
    Mutation(
        "grid-sigterm-not-passed-on",
        "curiofly/grid/backends.py",
        "    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None",
        "    previous = signal.getsignal(signal.SIGTERM) if main_thread else None",
        "a SIGTERM to the local grid leaves its workers training on",
        ("tests/grid/test_grid_runs.py::test_sigterm_to_the_grid_stops_its_workers_with_a_checkpoint",),
    ),
    Mutation(
        "report-default-target-last-arm",
        "curiofly/report/report.py",
        '    return "ppo-hcm" if "ppo-hcm" in arms else arms[0]',
        '    return "ppo-hcm" if "ppo-hcm" in arms else arms[-1]',
        "an ablation's report compares every arm with its last arm, not its whole preset",
        ("tests/report/test_report.py",),
    ),
    Mutation(
        "hcm-row-pair-gradient-transposed-taps",
        "curiofly/curiosity/hcm_nets.py",
        "        return None, torch.bmm(grad.transpose(1, 2), pairs)",
        "        return None, torch.bmm(grad.transpose(1, 2), pairs.flip(-1))",
        "the encoders' hand-written weight gradient reads the row pair's numbers in reverse order",
        ("tests/curiosity/test_hcm_networks.py",),
    ),
    Mutation(
        "hcm-bonus-windows-of-the-wrong-copy",
        "curiofly/curiosity/segments.py",
        "gather_row_windows(sequence.reshape(n * s, c), copy * s + start, length)",
        "gather_row_windows(sequence.reshape(n * s, c), (copy * s + start).roll(1), length)",
        "HCM scores each centre with another centre's window",
        ("tests/curiosity",),
    ),
    Mutation(
        "hcm-buffer-window-one-row-late",
        "curiofly/curiosity/buffer.py",
        "windows = gather_row_windows(self.rows, start.reshape(-1), length)",
        "windows = gather_row_windows(self.rows, start.reshape(-1) + 1, length)",
        "HCM trains on windows shifted one step from the segments it stored",
        ("tests/curiosity",),
    ),
    Mutation(
        "split-update-values-read-the-policy-column",
        "curiofly/algos/ppo_fused.py",
        "            err = out - returns[:, i - first_head : i - first_head + 1]  # (b, 1)",
        "            err = out - returns[:, i - 1 : i]  # (b, 1)",
        "the value heads' share of a split update fits each head to the previous head's return column",
        ("tests/algos/test_ppo_fused.py",),
    ),
    Mutation(
        "split-update-norm-per-share",
        "curiofly/algos/ppo_split.py",
        "        grad_norm = (policy_sq + value_sq).sqrt().sum()",
        "        grad_norm = (policy_sq.sqrt() + value_sq.sqrt()).sum()",
        "a split update reports the sum of its shares' gradient norms, not the norm over all tensors",
        ("tests/algos/test_ppo_fused.py",),
    ),
    Mutation(
        "split-update-log-std-not-stepped",
        "curiofly/algos/ppo_split.py",
        "            grad_of[id(step.model.log_std)] = self._log_std_grad",
        "            pass",
        "a split update leaves the learned log-std out of the policy's Adam steps",
        ("tests/algos/test_ppo_fused.py",),
    ),
    # ---- the action mean's bound loss (--ppo.mean-bound-coef)
    Mutation(
        "mean-bound-sign",
        PPO,
        "        excess = (mean - cfg.mean_bound).clamp(min=0.0) + (-cfg.mean_bound - mean).clamp(min=0.0)",
        "        excess = (mean + cfg.mean_bound).clamp(min=0.0) + (-cfg.mean_bound - mean).clamp(min=0.0)",
        "the reference update's bound loss costs every positive mean, not the ones beyond the bound",
        (T_PPO, "tests/algos/test_ppo_fused.py"),
    ),
    Mutation(
        "mean-bound-fused-gradient-halved",
        "curiofly/algos/ppo_fused.py",
        "        g_mean.add_(excess.mul_(2.0 * mean_bound_coef / b))",
        "        g_mean.add_(excess.mul_(mean_bound_coef / b))",
        "the fused step's bound-loss gradient is half the loss's",
        ("tests/algos/test_ppo_fused.py",),
    ),
    Mutation(
        "mean-bound-not-in-the-split-update",
        "curiofly/algos/ppo_fused.py",
        "                   mean_bound=cfg.mean_bound, mean_bound_coef=cfg.mean_bound_coef)  # fmt: skip",
        "                   mean_bound=cfg.mean_bound, mean_bound_coef=cfg.mean_bound_coef * (nets == 'all'))"
        "  # fmt: skip",
        "an update split over two threads drops the bound loss",
        ("tests/algos/test_ppo_fused.py",),
    ),
    # ---- the per-state log-std (--net.state-log-std)
    Mutation(
        "state-log-std-no-entropy-bonus",
        "curiofly/algos/ppo_fused.py",
        "        g_ls = zs2.sub_(1.0).mul_(g_logp.unsqueeze(1)).sub_(ent_coef / b)  # (b, A)",
        "        g_ls = zs2.sub_(1.0).mul_(g_logp.unsqueeze(1))  # (b, A)",
        "the fused step leaves the entropy bonus out of the per-state log-std's gradient",
        ("tests/algos/test_ppo_fused.py",),
    ),
    Mutation(
        "state-log-std-squash-without-its-derivative",
        "curiofly/algos/ppo_fused.py",
        "        g_raw = g_ls * (1.0 - squashed.square()) if state_range > 0.0 else g_ls",
        "        g_raw = g_ls",
        "the fused step passes the squashed offsets' gradient through tanh unchanged",
        ("tests/algos/test_ppo_fused.py",),
    ),
    Mutation(
        "state-log-std-rollout-uses-the-base-sigma",
        TRAINER,
        "                actions, logp = model.sample_with_noise(mean, noise[t], log_std)",
        "                actions, logp = model.sample_with_noise(mean, noise[t])",
        "the rollout draws and scores actions with the state-independent sigma",
        ("tests/train/test_collect.py",),
    ),
    Mutation(
        "state-log-std-export-keeps-every-output",
        "curiofly/export/deployable.py",
        "    if net_cfg.state_log_std:  # the mean's output rows only",
        "    if False:  # the mean's output rows only",
        "exports of a per-state-sigma policy keep the log-std offsets' output rows",
        ("tests/export/test_model_folder.py",),
    ),
    # ---- distillation and the noise draws
    Mutation(
        "distill-labels-unclipped",
        "curiofly/distill.py",
        "        label = label.clamp(-1.0, 1.0)",
        "        pass",
        "distillation labels are the teachers' raw means (up to 13), not the actions the env executes",
        (T_DISTILL,),
    ),
    Mutation(
        "distill-clip-without-straight-through",
        "curiofly/distill.py",
        "    executed = mean + (mean.clamp(-1.0, 1.0) - mean).detach()",
        "    executed = mean.clamp(-1.0, 1.0)",
        "a saturated student mean gets no gradient towards a label inside [-1, 1]",
        (T_DISTILL,),
    ),
    Mutation(
        "distill-teacher-always-flies",
        "curiofly/distill.py",
        "env.step(label if teacher_flies else own)",
        "env.step(label)",
        "the student never flies: no DAgger, only behaviour cloning",
        (T_DISTILL,),
    ),
    Mutation(
        "distill-other-teachers-unweighted",
        "curiofly/distill.py",
        "    return err.mean() if weight is None else (err * weight).sum() / weight.sum()",
        "    return err.mean()",
        "--other-teachers-weight is ignored in the fit",
        (T_DISTILL,),
    ),
    Mutation(
        "env-noise-seed-ignored",
        "curiofly/envs/batched.py",
        "            self._noise_gen.manual_seed(_noise_stream_seed(int(noise_seed)))",
        "            pass",
        "reset(noise_seed=...) keeps the seed's own motor noise",
        ("tests/envs/test_batched_env.py",),
    ),
    # ---- retrying failed starts in training
    Mutation(
        "retry-successes-too",
        "curiofly/train/start_retry.py",
        '        failed = done & ~info["episode"]["success"].to(torch.bool) & self._known',
        "        failed = done & self._known",
        "a start the policy solved is flown again as if it had failed",
        (T_RETRY,),
    ),
    Mutation(
        "retry-the-fresh-start",
        "curiofly/train/start_retry.py",
        "        self.env.set_next_starts(retry, self._start)",
        "        self.env.set_next_starts(retry, fresh)",
        "the retry repeats the episode just begun, not the one that failed",
        (T_RETRY,),
    ),
    Mutation(
        "env-reset-starts-forgotten",
        "curiofly/envs/batched.py",
        "        self._reset_starts = rows  # (their pool slots are redrawn already)",
        "        self._reset_starts = None",
        "after a reset, episode_starts reads pool slots the reset has redrawn already",
        (T_RETRY,),
    ),
)


@dataclass
class Outcome:
    mutation: Mutation
    status: str  # caught | survived | stale | ambiguous | timeout | error
    by: str  # the first failing test, or a note
    seconds: float


def repository_files(root: Path) -> list[str]:
    """Files git knows (tracked, or untracked and not ignored), relative to ``root``."""
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=root, check=True, capture_output=True,
    )  # fmt: skip
    return [f for f in out.stdout.decode().split("\0") if f and (root / f).is_file()]


def copy_repository(root: Path, target: Path) -> None:
    for rel in repository_files(root):
        dest = target / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, dest)


def fragment_count(root: Path, m: Mutation) -> int:
    path = root / m.path
    return path.read_text().count(m.original) if path.exists() else 0


_FAILED = re.compile(r"^(?:FAILED|ERROR) (\S+)", re.MULTILINE)


FIRST_ENV = "CURIOFLY_MUTATION_FIRST"
PLUGIN = "_mutation_first"
PLUGIN_SOURCE = f'''"""Written by tools/mutation_check.py: the tests named in ${FIRST_ENV} run first."""
import os


def pytest_collection_modifyitems(session, config, items):
    first = [p for p in os.environ.get("{FIRST_ENV}", "").split("\\n") if p]

    def named(nodeid):
        return any(nodeid == p or nodeid.startswith((p + "::", p + "[", p + "/")) for p in first)

    items.sort(key=lambda item: not named(item.nodeid))  # stable: otherwise the suite's own order
'''


def run_pytest(
    copy: Path, tests: tuple[str, ...], timeout: float, first: tuple[str, ...] = ()
) -> tuple[int | None, str]:
    """``pytest -x`` in the copy on ``tests`` (empty: the default suite, with ``first`` run first)."""
    env = {**os.environ, INNER_ENV: "1", "PYTHONDONTWRITEBYTECODE": "1", FIRST_ENV: "\n".join(first)}
    env.pop("PYTHONPATH", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-rfE", "-p", "no:cacheprovider", *tests]
    if first:
        (copy / f"{PLUGIN}.py").write_text(PLUGIN_SOURCE)
        cmd += ["-p", PLUGIN]
    try:
        proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, ""
    return proc.returncode, proc.stdout + proc.stderr


def check_import_location(copy: Path) -> None:
    """The tests in the copy must import the copy's package, not an installed one."""
    out = subprocess.run(
        [sys.executable, "-c", "import curiofly; print(curiofly.__file__)"],
        cwd=copy, capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
    )  # fmt: skip
    where = Path(out.stdout.strip()).resolve()
    if copy.resolve() not in where.parents:
        raise SystemExit(f"mutation_check: the copy imports curiofly from {where}, not from {copy}")


def evaluate(m: Mutation, copy: Path, full: bool, timeout: float) -> Outcome:
    count = fragment_count(copy, m)
    if count != 1:
        status = "stale" if count == 0 else "ambiguous"
        return Outcome(m, status, f"fragment found {count} times in {m.path}", 0.0)
    path = copy / m.path
    source = path.read_text()
    start = time.perf_counter()
    try:
        path.write_text(source.replace(m.original, m.replacement))
        rc, output = (
            run_pytest(copy, (), timeout, first=m.tests) if full else run_pytest(copy, m.tests, timeout)
        )
    finally:
        path.write_text(source)
    seconds = time.perf_counter() - start
    if rc is None:
        return Outcome(m, "timeout", f"no result within {timeout:.0f} s", seconds)
    if rc == 0:
        return Outcome(m, "survived", "-", seconds)
    failed = _FAILED.findall(output)
    if rc == 1 and failed:
        return Outcome(m, "caught", failed[0], seconds)
    tail = output.strip().splitlines()[-1] if output.strip() else f"exit {rc}"
    return Outcome(m, "caught", f"(pytest exit {rc}: {tail[:80]})", seconds)


def table(outcomes: list[Outcome]) -> str:
    width = max(len(o.mutation.name) for o in outcomes)
    lines = [f"{'mutation':<{width}}  {'result':<9}  {'time':>6}  by"]
    for o in outcomes:
        lines.append(f"{o.mutation.name:<{width}}  {o.status:<9}  {o.seconds:5.1f}s  {o.by}")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="tools/mutation_check.py",
        description="Apply one-line bugs to a copy of the repository and check that the tests fail on each.",
    )
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument(
        "--only", action="append", metavar="NAME", default=[], help="run only this mutation (repeatable)"
    )
    parser.add_argument(
        "--full",
        action="store_true",
        help="run the whole default suite for each mutation (its mapped tests first, for speed)",
    )
    parser.add_argument(
        "--no-baseline", action="store_true", help="skip the run of the unmutated tests first"
    )
    parser.add_argument("--timeout", type=float, default=1200.0, help="seconds per pytest run (default 1200)")
    parser.add_argument("--root", type=Path, default=ROOT, help="the repository to copy (default: this one)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.list:
        width = max(len(m.name) for m in MUTATIONS)
        for m in MUTATIONS:
            print(f"{m.name:<{width}}  {m.path}: {m.description}")
        return 0
    names = {m.name for m in MUTATIONS}
    unknown = [n for n in args.only if n not in names]
    if unknown:
        print(f"mutation_check: unknown mutation(s) {unknown}; see --list", file=sys.stderr)
        return 2
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a kill still removes the copy
    with tempfile.TemporaryDirectory(prefix="curiofly-mutants-") as tmp:
        copy = Path(tmp) / "repo"
        copy_repository(args.root.resolve(), copy)
        check_import_location(copy)
        if not args.no_baseline:
            tests = () if args.full else tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            rc, output = run_pytest(copy, tests, args.timeout)
            if rc != 0:
                print(output[-4000:], file=sys.stderr)
                print("mutation_check: the unmutated tests fail; fix that first", file=sys.stderr)
                return 2
        outcomes = []
        for m in chosen:
            outcome = evaluate(m, copy, args.full, args.timeout)
            print(f"{m.name}: {outcome.status} {outcome.by}", file=sys.stderr, flush=True)
            outcomes.append(outcome)
    print(table(outcomes))
    bad = [o for o in outcomes if o.status not in ("caught", "timeout")]
    caught = sum(o.status in ("caught", "timeout") for o in outcomes)
    print(
        f"\n{caught}/{len(outcomes)} mutations caught"
        + (f"; not caught: {[o.mutation.name for o in bad]}" if bad else "")
    )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
