"""Times MuJoCo's step on the MJCF that `sim_vs_mujoco` writes from configs/robots/a1.ron: the
robot standing under the joint PD of its position actuators (the model's), in batches after a
second of settling. Prints one line: `mujoco <version>
<median µs per step> <lowest trunk height, m>`."""
import sys
import time

import mujoco

path = sys.argv[1]
q_home = [float(v) for v in sys.argv[2].split(",")]
steps, batches = int(sys.argv[3]), int(sys.argv[4])
m = mujoco.MjModel.from_xml_path(path)
d = mujoco.MjData(m)
d.qpos[2] += 0.01  # the rapier world's clearance
d.qpos[7:19] = q_home
d.ctrl[:] = q_home
mujoco.mj_forward(m, d)
mujoco.mj_step(m, d, nstep=1000)
times = []
lowest = float("inf")
for _ in range(batches):
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=steps)
    times.append((time.perf_counter() - t0) / steps * 1e6)
    lowest = min(lowest, d.qpos[2])
times.sort()
print("mujoco", mujoco.__version__, times[len(times) // 2], lowest)
