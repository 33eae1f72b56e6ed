"""Seeded, deterministic synthetic traffic at an urban intersection: ground truth and
perception output.

    from replay.generate.scenario import ScenarioConfig, generate
    scenario = generate(ScenarioConfig(duration_s=20.0, agents=20, seed=0))
    for step in scenario.perception():   # DetectionFrames in base_link
        ...

Ground truth is kept per agent *slot* (a slot hosts one agent after another:
when an agent leaves the map a new one, with a new id, enters). Arrays are in
``map`` at the output rate; ``valid[n, i]`` says whether slot n holds an agent
at step i. The same config always gives the same scenario, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from replay.generate import cues
from replay.generate.agents import slot_kinds
from replay.generate.perception import perceive
from replay.generate.sim import simulate
from replay.generate.truth import PerceptionStep, ScenarioConfig, ScenarioTruth
from tracking.types import NUM_KEYPOINTS, DetectionFrame, FloatArray


@dataclass(frozen=True, eq=False)
class Scenario(ScenarioTruth):
    """A generated scenario: its ground truth (:class:`~replay.generate.truth.ScenarioTruth`)
    and the perception output made from it (:mod:`replay.generate.perception`)."""

    def perception(self) -> Iterator[PerceptionStep]:
        """The perception output step by step (each step seeded on its own)."""
        for i in range(self.steps):
            yield perceive(self, i)

    @cached_property
    def detection_frames(self) -> tuple[DetectionFrame, ...]:
        """All perception frames (built on first use)."""
        return tuple(p.frame for p in self.perception())


def _empty(n: int, s: int, *tail: int) -> FloatArray:
    return np.zeros((n, s, *tail))


def generate(config: ScenarioConfig) -> Scenario:
    """Simulate the scenario ``config`` describes (deterministic in ``config``)."""
    rng = np.random.default_rng([config.seed, 0])
    sub, steps = config.substeps, config.steps
    dt_sim = 1.0 / (config.rate_hz * sub)
    result = simulate(slot_kinds(config.agents), steps * sub, dt_sim, rng)
    n = config.agents
    slot_agent = np.full((n, steps), -1, dtype=np.int64)
    arrays = {k: _empty(n, steps) for k in ("yaw", "speed", "yaw_rate", "steer", "head")}
    xy = _empty(n, steps, 2)
    vel = _empty(n, steps, 2)
    kps = _empty(n, steps, NUM_KEYPOINTS, 3)
    for life, slot in zip(result.lives, result.slot_of, strict=True):
        m = cues.motion(life, dt_sim)
        first = life.start_step
        for k in range(len(life.s_m)):
            if (first + k) % sub:
                continue
            i = (first + k) // sub
            slot_agent[slot, i] = life.info.agent_id
            xy[slot, i] = m.xy_m[k]
            vel[slot, i] = m.vel_xy_mps[k]
            arrays["yaw"][slot, i] = math.remainder(float(m.heading_rad[k]), math.tau)
            arrays["speed"][slot, i] = m.speed_mps[k]
            arrays["yaw_rate"][slot, i] = m.yaw_rate_rps[k]
            arrays["steer"][slot, i] = m.steer_rad[k]
            arrays["head"][slot, i] = m.head_yaw_rad[k]
            kps[slot, i] = cues.keypoints(life, m, k)
    ego = cues.motion(result.ego, dt_sim)
    idx = np.arange(steps) * sub
    return Scenario(
        config=config,
        t_ns=config.start_time_ns + np.arange(steps, dtype=np.int64) * config.dt_ns,
        slot_agent=slot_agent,
        xy_m=xy,
        yaw_rad=arrays["yaw"],
        speed_mps=arrays["speed"],
        yaw_rate_rps=arrays["yaw_rate"],
        vel_xy_mps=vel,
        steer_rad=arrays["steer"],
        head_yaw_rad=arrays["head"],
        keypoints_xyz_m=kps,
        ego_xy_m=ego.xy_m[idx],
        ego_yaw_rad=np.remainder(ego.heading_rad[idx] + np.pi, 2 * np.pi) - np.pi,
        ego_speed_mps=ego.speed_mps[idx],
        ego_yaw_rate_rps=ego.yaw_rate_rps[idx],
        agents={life.info.agent_id: life.info for life in result.lives},
    )
