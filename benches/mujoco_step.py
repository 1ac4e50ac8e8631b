"""MuJoCo's side of `sim_vs_mujoco`: loads the MJCF the bench wrote from a robot file of configs/robots,
stands the robot under the joint PD of its position actuators for a second, then answers the
bench on stdin, one line at a time: `step N` steps N times and prints the µs per step;
`height` prints the trunk's height, m. The bench alternates these batches with rapier's, so
both see the same machine (on this VM a simulator's speed moves by tens of percent from one
minute to the next)."""
import sys
import time

import mujoco

path = sys.argv[1]
q_home = [float(v) for v in sys.argv[2].split(",")]
m = mujoco.MjModel.from_xml_path(path)
d = mujoco.MjData(m)
d.qpos[2] += 0.01  # the rapier world's clearance
d.qpos[7:19] = q_home
d.ctrl[:] = q_home
mujoco.mj_forward(m, d)
mujoco.mj_step(m, d, nstep=1000)
print("mujoco", mujoco.__version__, flush=True)
for line in sys.stdin:
    words = line.split()
    if words[:1] == ["step"]:
        n = int(words[1])
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n)
        print((time.perf_counter() - t0) / n * 1e6, flush=True)
    elif words[:1] == ["height"]:
        print(d.qpos[2], flush=True)
