"""Draw the IPM as a viewer draws sim_node's /ntv/markers (visualization_msgs/MarkerArray).

The markers of the sample of largest chassis roll of the 8 m/s slalom (driver tilt) are
built by ntv_sim.scene and made into the message as sim_node makes it
(ntv_sim.sim_node.marker_array), and drawn from the message content alone in the view
from behind (base_link y-z, y to the left): LINE_STRIPs as lines, CYLINDERs and CUBEs as
their outlines.

    .venv/bin/python tools/draw_markers.py notes/figures/ipm_markers.png   # sourced shell
"""
import math
from pathlib import Path
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np


def _rot(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def draw(arr, ax):
    """Each marker's outline in the y-z plane (the view from behind, left to the left)."""
    for m in arr.markers:
        c = (m.color.r, m.color.g, m.color.b)
        if m.type == 4:                                   # LINE_STRIP
            ax.plot([-p.y for p in m.points], [p.z for p in m.points], color=c, lw=2)
            continue
        r = _rot(m.pose.orientation)
        half = np.array([m.scale.x, m.scale.y, m.scale.z]) / 2
        corners = [r @ (half * np.array(s)) for s in
                   ((1, 1, 1), (1, -1, 1), (1, -1, -1), (1, 1, -1))]
        if m.type == 3:                                   # CYLINDER: side view of a disc
            axis = r @ np.array([0, 0, half[2]])
            radial = np.array([0.0, -axis[2], axis[1]])
            radial *= half[0] / max(np.linalg.norm(radial), 1e-12)
            corners = [axis + radial, -axis + radial, -axis - radial, axis - radial]
        p0 = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
        pts = [p0 + v for v in corners] + [p0 + corners[0]]
        ax.fill([-p[1] for p in pts], [p[2] for p in pts], color=c,
                alpha=0.35 if m.type == 1 else 0.8)


def main(out: str) -> int:
    from ntv_sim import scene, vehicle
    from ntv_sim.run import RunRequest, simulate_run
    req = RunRequest(model='ipm', scenario='slalom', speed_mps=8.0, tilt='driver',
                     duration_s=None, seed=0, noise=False)
    motion = simulate_run(req).motion
    k = int(np.argmax(np.abs(motion.body_roll[:, 0])))
    q = motion.extra['q'][k]
    from ntv_sim.sim_node import marker_array  # what sim_node publishes
    arr = marker_array(scene.markers(vehicle.load().model, q, float(motion.t[k])))
    fig, ax = plt.subplots(figsize=(6, 4.2))
    draw(arr, ax)
    roll = motion.body_roll[k]
    ax.set_title(f'IPM slalom 8 m/s, t = {motion.t[k]:.2f} s: roll m_b1 '
                 f'{math.degrees(roll[0]):.1f} deg, m_b2 {math.degrees(roll[1]):.1f} deg\n'
                 f'drawn from the {len(arr.markers)} markers of /ntv/markers (view from behind)',
                 fontsize=9)
    ax.set_xlabel('-y (m), right of the vehicle to the right')
    ax.set_ylabel('z (m)')
    ax.set_aspect('equal')
    ax.set_xlim(-0.9, 0.9)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f'{out}: {len(arr.markers)} markers, sample {k}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else 'notes/figures/ipm_markers.png'))
