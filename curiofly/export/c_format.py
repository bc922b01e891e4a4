"""``curiofly export RUN --format c``: the deployable policy as dependency-free C99 for firmware.

Two files, ``STEM.h`` and ``STEM.c``: the weights and the normaliser as ``static const float`` arrays
(about 300 kB of flash for the paper's 256-wide network), and one function

    void curiofly_policy_forward(const float obs[38], float act[4]);

that computes `curiofly.export.deployable.DeployablePolicy` in float32: no heap, no globals written
(reentrant), about 2.3 kB of stack (the normalised observation and two hidden layers), and from libm only
``tanhf`` (the normaliser's 1/sqrt is precomputed into the array; a policy with goal-frame or
collision-course features, `curiofly.nets.obs_features`, computes them first and needs ``sqrtf`` too, one
with range features ``sqrt``, as those are computed in double). The literals are printed with nine
significant digits, which round-trip every float32 exactly.

`run_c_policy` compiles the pair with a small test program (the system C compiler, ``cc -std=c99 -Wall
-Werror -O2``) and runs it on observations: the export checks itself with it when a compiler is found, and
so does the test suite.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import torch

from curiofly.envs.observation import MAX_OBSTACLES, OBS_INDEX
from curiofly.export.deployable import (
    DeployablePolicy,
    ExportCheckError,
    PolicySource,
    check_outputs,
    metadata,
)
from curiofly.nets.obs_features import (
    COLLISION_HORIZON,
    COLLISION_MIN_SPEED_SQ,
    GOAL_FRAME_DIM,
    GOAL_FRAME_MIN_RADIUS,
    RANGE_DTYPE,
    RANGE_FADE_RADIUS,
    RANGE_HIT_RADIUS,
    RANGE_MAX,
)
from curiofly.train.checkpoint import atomic_write_text

__all__ = ["CFLAGS", "DEFAULT_STEM", "FUNCTION", "c_compiler", "c_paths", "c_sources", "run_c_policy",
           "write_c"]  # fmt: skip

FUNCTION = "curiofly_policy_forward"
DEFAULT_STEM = "curiofly_policy"
"""File stem when ``--out`` names a folder."""
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def c_paths(out: str | Path) -> tuple[Path, Path]:
    """(header, source) paths of ``--out``: ``DIR/`` or an existing folder -> DIR/curiofly_policy.{h,c};
    ``PATH``, ``PATH.c`` or ``PATH.h`` -> PATH.h and PATH.c.

    >>> [p.name for p in c_paths("fw/policy.c")]
    ['policy.h', 'policy.c']
    """
    text = str(out)
    path = Path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        path = path / DEFAULT_STEM
    elif path.suffix in (".c", ".h"):
        path = path.with_suffix("")
    return path.with_name(path.name + ".h"), path.with_name(path.name + ".c")


def _lines(literals: list[str], per_line: int, indent: str) -> str:
    """A C initialiser body: ``literals`` comma-separated, ``per_line`` to a line."""
    lines = [", ".join(literals[i : i + per_line]) for i in range(0, len(literals), per_line)]
    return "\n" + ",\n".join(indent + line for line in lines) + "\n"


def _floats(values: torch.Tensor, per_line: int = 6, indent: str = "    ") -> str:
    """A C initialiser body of float32 ``values`` (1-D or 2-D), nine significant digits each."""
    if values.dim() == 2:
        rows = [_floats(row, per_line, indent + "    ") for row in values]
        return "\n" + ",\n".join(f"{indent}{{{row}{indent}}}" for row in rows) + "\n"
    return _lines([f"{v:.8e}f" for v in values.to(torch.float32).tolist()], per_line, indent)


def _doubles(values: torch.Tensor, per_line: int = 4, indent: str = "    ") -> str:
    """A C initialiser body of 1-D float64 ``values``, seventeen significant digits each (exact)."""
    return _lines([f"{v:.16e}" for v in values.to(torch.float64).tolist()], per_line, indent)


def c_sources(policy: DeployablePolicy, source: PolicySource, stem: str = DEFAULT_STEM) -> tuple[str, str]:
    """(header text, source text) of ``policy``; the source includes ``"<stem>.h"``."""
    net = policy.net
    obs_dim, act_dim, split, hidden = policy.obs_dim, policy.act_dim, net.split, net.first.out_features
    in_dim = int(policy.obs_mean.shape[0])
    tail = in_dim - split
    goal_frame, nearest_first = policy.features.goal_frame, policy.features.nearest_first
    collision = policy.features.collision
    if policy.features.turning:
        raise ValueError(
            "the C export does not implement --net.collision-path turning; export it as ONNX or TorchScript"
        )
    rays = policy.features.range_rays
    final = "tanhf(s)" if policy.squash == "tanh" else "clampf(s, -1.0f, 1.0f)"  # the command the env got
    needs = ["tanhf"] + ["sqrtf"] * bool(goal_frame or collision) + ["sqrt"] * bool(rays)
    libm = ", ".join(needs[:-1]) + " and " + needs[-1] if len(needs) > 1 else needs[0]
    named = ((goal_frame, "goal-frame"), (collision, "collision-course"), (rays, "range"))
    appended = [name for on, name in named if on]
    input_is = "the observation" + (f", then its {' and '.join(appended)} features" if appended else "")
    tail_is = "obstacles, goal distance" + (", features" if appended else "")
    guard = re.sub(r"\W", "_", stem).upper() + "_H"
    info = "\n".join(f" * {k}: {v}" for k, v in metadata(policy, source, "c").items())
    header = f"""/*
 * Generated by `curiofly export --format c`; do not edit.
{info}
 */
#ifndef {guard}
#define {guard}

#define CURIOFLY_POLICY_OBS_DIM {obs_dim}
#define CURIOFLY_POLICY_ACT_DIM {act_dim}

#ifdef __cplusplus
extern "C" {{
#endif

/* obs: the raw observation (SPEC section 3 order); act: the {act_dim} motor commands in [-1, 1].
 * No allocation, no state: safe to call from any context, about 2.3 kB of stack. */
void {FUNCTION}(const float obs[CURIOFLY_POLICY_OBS_DIM], float act[CURIOFLY_POLICY_ACT_DIM]);

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""
    w = {name: getattr(net, name) for name in ("first", "second", "out")}
    input_steps = (
        (_NEAREST_FIRST_CALL if nearest_first else "")
        + (_GOAL_FRAME_CALL if goal_frame else "")
        + (_COLLISION_CALL.format(at=obs_dim + GOAL_FRAME_DIM * goal_frame) if collision else "")
        + (_RANGE_CALL.format(at=in_dim - rays) if rays else "")
    )
    helpers = (
        (_NEAREST_FIRST_C if nearest_first else "")
        + (_GOAL_FRAME_OF_C if goal_frame or collision else "")
        + (_GOAL_FRAME_C if goal_frame else "")
        + (_COLLISION_C if collision else "")
        + (_range_c(rays) if rays else "")
    )
    source_text = f"""/* Generated by `curiofly export --format c` from {source.run}
 * (iteration {source.iteration}); do not edit. C99, libm's {libm} only. See {stem}.h. */
#include "{stem}.h"

#include <math.h>

#define OBS_DIM {obs_dim}
#define IN_DIM {in_dim}   /* the network's input: {input_is} */
#define SPLIT {split}   /* leading entries into the first layer (odometry, previous command) */
#define TAIL {tail}     /* the rest ({tail_is}) joins at the second layer */
#define HIDDEN {hidden}
#define ACT_DIM {act_dim}

/* Observation normaliser: z = clip((obs - mean) * inv_std, -OBS_CLIP, OBS_CLIP). */
static const float OBS_CLIP = {policy.obs_clip:.8e}f;
static const float obs_mean[IN_DIM] = {{{_floats(policy.obs_mean)}}};
static const float obs_inv_std[IN_DIM] = {{{_floats(policy.obs_inv_std)}}};

/* Policy mean: tanh(W1 z[:SPLIT] + b1) ++ z[SPLIT:] -> tanh(W2 . + b2) -> W3 . + b3. */
static const float w1[HIDDEN][SPLIT] = {{{_floats(w["first"].weight.detach())}}};
static const float b1[HIDDEN] = {{{_floats(w["first"].bias.detach())}}};
static const float w2[HIDDEN][HIDDEN + TAIL] = {{{_floats(w["second"].weight.detach())}}};
static const float b2[HIDDEN] = {{{_floats(w["second"].bias.detach())}}};
static const float w3[ACT_DIM][HIDDEN] = {{{_floats(w["out"].weight.detach())}}};
static const float b3[ACT_DIM] = {{{_floats(w["out"].bias.detach())}}};

static float clampf(float x, float lo, float hi) {{
    return x < lo ? lo : (x > hi ? hi : x);
}}
{helpers}
void {FUNCTION}(const float obs[OBS_DIM], float act[ACT_DIM]) {{
    float z[IN_DIM];
    float h1[HIDDEN + TAIL]; /* the first layer's output, then the input's tail */
    float h2[HIDDEN];
    int i, j;
    for (i = 0; i < OBS_DIM; ++i) z[i] = obs[i];
{input_steps}    for (i = 0; i < IN_DIM; ++i) {{
        z[i] = clampf((z[i] - obs_mean[i]) * obs_inv_std[i], -OBS_CLIP, OBS_CLIP);
    }}
    for (i = 0; i < HIDDEN; ++i) {{
        float s = b1[i];
        for (j = 0; j < SPLIT; ++j) s += w1[i][j] * z[j];
        h1[i] = tanhf(s);
    }}
    for (j = 0; j < TAIL; ++j) h1[HIDDEN + j] = z[SPLIT + j];
    for (i = 0; i < HIDDEN; ++i) {{
        float s = b2[i];
        for (j = 0; j < HIDDEN + TAIL; ++j) s += w2[i][j] * h1[j];
        h2[i] = tanhf(s);
    }}
    for (i = 0; i < ACT_DIM; ++i) {{
        float s = b3[i];
        for (j = 0; j < HIDDEN; ++j) s += w3[i][j] * h2[j];
        act[i] = {final};
    }}
}}
"""
    return header, source_text


_NEAREST_FIRST_CALL = """    obstacles_nearest_first(z);\n"""
_GOAL_FRAME_CALL = """    append_goal_frame_features(z);\n"""
_OB, _ROT, _VEL = (OBS_INDEX[k].start for k in ("obstacles", "rotation", "lin_vel_body"))
_NEAREST_FIRST_C = f"""
/* The obstacle slots sorted by XY distance, nearest first (curiofly.nets.obs_features), in place: an
 * insertion sort of the (dx, dy, dist) triplets, stable like the original's ranks (ties keep the order). */
static void obstacles_nearest_first(float in[IN_DIM]) {{
    int i, j, k;
    for (i = 1; i < {MAX_OBSTACLES}; ++i) {{
        for (j = i; j > 0 && in[{_OB} + 3 * (j - 1) + 2] > in[{_OB} + 3 * j + 2]; --j) {{
            for (k = 0; k < 3; ++k) {{
                float t = in[{_OB} + 3 * (j - 1) + k];
                in[{_OB} + 3 * (j - 1) + k] = in[{_OB} + 3 * j + k];
                in[{_OB} + 3 * j + k] = t;
            }}
        }}
    }}
}}
"""
_GOAL_FRAME_OF_C = f"""
/* The goal-frame features of obs (curiofly.nets.obs_features): per obstacle its offset along and across
 * the line to the goal, then the velocity in the goal frame (the rotation block times the body velocity). */
static void goal_frame_of(const float *obs, float out[{GOAL_FRAME_DIM}]) {{
    float r, ux, uy;
    int i, k;
    r = sqrtf(obs[0] * obs[0] + obs[1] * obs[1]);
    if (r < {GOAL_FRAME_MIN_RADIUS:.8e}f) r = {GOAL_FRAME_MIN_RADIUS:.8e}f;
    ux = -obs[0] / r;
    uy = -obs[1] / r;
    for (i = 0; i < {MAX_OBSTACLES}; ++i) {{
        float dx = obs[{_OB} + 3 * i], dy = obs[{_OB} + 3 * i + 1];
        out[2 * i] = dx * ux + dy * uy;
        out[2 * i + 1] = dy * ux - dx * uy;
    }}
    for (i = 0; i < 3; ++i) {{
        float s = 0.0f;
        for (k = 0; k < 3; ++k) s += obs[{_ROT} + 3 * i + k] * obs[{_VEL} + k];
        out[{2 * MAX_OBSTACLES} + i] = s;
    }}
}}
"""
_GOAL_FRAME_C = """
/* The goal-frame features of in[:OBS_DIM], written after it. */
static void append_goal_frame_features(float in[IN_DIM]) {
    goal_frame_of(in, in + OBS_DIM);
}
"""
_COLLISION_CALL = """    append_collision_features(z, {at});\n"""
_COLLISION_C = f"""
/* The collision-course features of in[:OBS_DIM] (curiofly.nets.obs_features), written from in[at]: per
 * obstacle the miss distance and the time of closest approach of a straight flight at the XY velocity. */
static void append_collision_features(float in[IN_DIM], int at) {{
    float gf[{GOAL_FRAME_DIM}], vx, vy, speed_sq;
    int i;
    goal_frame_of(in, gf);
    vx = gf[{2 * MAX_OBSTACLES}];
    vy = gf[{2 * MAX_OBSTACLES + 1}];
    speed_sq = vx * vx + vy * vy;
    if (speed_sq < {COLLISION_MIN_SPEED_SQ:.8e}f) speed_sq = {COLLISION_MIN_SPEED_SQ:.8e}f;
    for (i = 0; i < {MAX_OBSTACLES}; ++i) {{
        float ox = gf[2 * i], oy = gf[2 * i + 1];
        float t = clampf((ox * vx + oy * vy) / speed_sq, 0.0f, {COLLISION_HORIZON:.8e}f);
        float mx = ox - vx * t, my = oy - vy * t;
        in[at + 2 * i] = sqrtf(mx * mx + my * my);
        in[at + 2 * i + 1] = t;
    }}
}}
"""
_RANGE_CALL = """    append_range_features(z, {at});\n"""


def _range_c(rays: int) -> str:
    """The range features in C, their rays' directions as float64 tables of the PyTorch module's own."""
    angle = torch.arange(rays, dtype=RANGE_DTYPE) * (2.0 * torch.pi / rays)
    reach, hit_sq = f"{RANGE_MAX!r}", f"{RANGE_HIT_RADIUS**2!r}"
    return f"""
/* The range features of in[:OBS_DIM] (curiofly.nets.obs_features), written from in[at]: along each of
 * {rays} rays evenly spaced in the goal frame (ray 0 to the goal, counter-clockwise) the proximity
 * 1 - d / reach of the first obstacle hit circle it enters, faded within {RANGE_FADE_RADIUS:g} m of
 * the goal. In double, as the PyTorch module: where a ray grazes a circle, float rounding of the
 * offsets moves the proximity by up to 1e-5. */
static const double ray_cos[{rays}] = {{{_doubles(torch.cos(angle))}}};
static const double ray_sin[{rays}] = {{{_doubles(torch.sin(angle))}}};
static void append_range_features(float in[IN_DIM], int at) {{
    double r, ux, uy, fade, along[{MAX_OBSTACLES}], across[{MAX_OBSTACLES}];
    int i, k;
    r = sqrt((double)in[0] * in[0] + (double)in[1] * in[1]);
    ux = -(double)in[0] / (r > 1e-6 ? r : 1e-6);
    uy = -(double)in[1] / (r > 1e-6 ? r : 1e-6);
    fade = r / {RANGE_FADE_RADIUS!r} < 1.0 ? r / {RANGE_FADE_RADIUS!r} : 1.0;
    for (i = 0; i < {MAX_OBSTACLES}; ++i) {{
        double dx = in[{_OB} + 3 * i], dy = in[{_OB} + 3 * i + 1];
        along[i] = dx * ux + dy * uy;
        across[i] = dy * ux - dx * uy;
    }}
    for (k = 0; k < {rays}; ++k) {{
        double best = {reach};
        for (i = 0; i < {MAX_OBSTACLES}; ++i) {{
            if (!(in[{_OB} + 3 * i + 2] > 0.0f)) continue; /* an empty slot (Hover's) */
            double t = along[i] * ray_cos[k] + across[i] * ray_sin[k];
            double centre_sq = along[i] * along[i] + across[i] * across[i];
            double miss_sq = centre_sq - t * t, d = {reach};
            if (centre_sq < {hit_sq}) d = 0.0;
            else if (miss_sq < {hit_sq} && t > 0.0) d = t - sqrt({hit_sq} - miss_sq);
            d = d < 0.0 ? 0.0 : (d > {reach} ? {reach} : d);
            if (d < best) best = d;
        }}
        in[at + k] = (float)((1.0 - best / {reach}) * fade);
    }}
}}
"""


_TEST_MAIN = """/* Test driver: float32 observations (M x OBS) in argv[1] -> actions (M x ACT) in argv[2] */
#include <stdio.h>

#include "{stem}.h"

int main(int argc, char **argv) {{
    float obs[CURIOFLY_POLICY_OBS_DIM], act[CURIOFLY_POLICY_ACT_DIM];
    FILE *in, *out;
    if (argc != 3) return 2;
    in = fopen(argv[1], "rb");
    out = fopen(argv[2], "wb");
    if (!in || !out) return 3;
    while (fread(obs, sizeof obs, 1, in) == 1) {{
        {function}(obs, act);
        if (fwrite(act, sizeof act, 1, out) != 1) return 4;
    }}
    fclose(in);
    return fclose(out) == 0 ? 0 : 5;
}}
"""


def c_compiler() -> str | None:
    """The system C compiler: ``$CC``, else the first of cc, gcc, clang on PATH; None if there is none."""
    for name in (os.environ.get("CC", ""), "cc", "gcc", "clang"):
        if name and (found := shutil.which(name)):
            return found
    return None


def run_c_policy(header: Path, source: Path, obs: np.ndarray, compiler: str | None = None) -> np.ndarray:
    """Compile ``source`` with a test driver (`CFLAGS`) and run it on ``obs`` (M, O): actions (M, A).

    Raises:
        ExportCheckError: no C compiler, or compiling or running failed (with the compiler's message).
    """
    cc = compiler or c_compiler()
    if cc is None:
        raise ExportCheckError("no C compiler found (set CC or install cc, gcc or clang)")
    with tempfile.TemporaryDirectory(prefix="curiofly-c-") as tmp:
        work = Path(tmp)
        main = work / "main.c"
        main.write_text(_TEST_MAIN.format(stem=header.stem, function=FUNCTION))
        exe, obs_file, act_file = work / "policy_test", work / "obs.bin", work / "act.bin"
        cmd = [cc, *CFLAGS, "-I", str(header.parent), "-o", str(exe), str(main), str(source), "-lm"]
        built = subprocess.run(cmd, capture_output=True, text=True)
        if built.returncode != 0:
            raise ExportCheckError(f"{' '.join(cmd)} failed: {built.stderr.strip()}")
        np.ascontiguousarray(obs, dtype=np.float32).tofile(obs_file)
        ran = subprocess.run([str(exe), str(obs_file), str(act_file)], capture_output=True, text=True)
        if ran.returncode != 0:
            raise ExportCheckError(f"the compiled C policy exited with status {ran.returncode}")
        out = np.fromfile(act_file, dtype=np.float32)
    return out.reshape(len(obs), -1)


def write_c(policy: DeployablePolicy, source: PolicySource, out: str | Path, obs: np.ndarray) -> tuple[
        Path, Path, float | None]:  # fmt: skip
    """Write ``STEM.h`` and ``STEM.c`` (`c_paths`), checked first, if a C compiler exists, against the
    PyTorch module on ``obs`` (M, O).

    Returns:
        (header, source, the largest absolute difference, or None where no compiler was found).

    Raises:
        ExportCheckError: a difference above `curiofly.export.deployable.TOLERANCE` (nothing written).
    """
    header_path, source_path = c_paths(out)
    header, source_text = c_sources(policy, source, header_path.stem)
    worst = None
    if c_compiler() is not None:
        with tempfile.TemporaryDirectory(prefix="curiofly-c-") as tmp:
            h, c = Path(tmp) / header_path.name, Path(tmp) / source_path.name
            h.write_text(header)
            c.write_text(source_text)
            got = run_c_policy(h, c, obs)
        with torch.no_grad():
            reference = policy(torch.from_numpy(obs)).numpy()
        worst = check_outputs(reference, got, "the C policy (compiled with the system cc)")
    atomic_write_text(header_path, header)
    atomic_write_text(source_path, source_text)
    return header_path, source_path, worst
