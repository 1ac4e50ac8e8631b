"""Times MuJoCo's step on the MJCF that `sim_vs_mujoco` writes from configs/robots/a1.ron: the
robot settled into its stand under a joint PD, then stepped with those torques held, as the
rapier bench does. Prints one line: `mujoco <version> <µs per step> <trunk height m>`."""
import sys
import time

import mujoco

path, q_home, kp, kd, steps = sys.argv[1], [float(v) for v in sys.argv[2].split(",")], float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
m = mujoco.MjModel.from_xml_path(path)
d = mujoco.MjData(m)
d.qpos[2] += 0.01  # the rapier world's clearance
d.qpos[7:19] = q_home
mujoco.mj_forward(m, d)
for _ in range(1000):
    d.ctrl[:] = kp * (q_home - d.qpos[7:19]) - kd * d.qvel[6:18]
    mujoco.mj_step(m, d)
times = []
for _ in range(5):
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=steps)
    times.append((time.perf_counter() - t0) / steps * 1e6)
times.sort()
print("mujoco", mujoco.__version__, times[len(times) // 2], d.qpos[2])
