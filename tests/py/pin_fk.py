"""Forward kinematics with pinocchio (the `pin` wheel), the independent reference for
`wamdata_ingest::kinematics`.

argv[1]: a JSON file {"urdf", "base_link", "tip_link", "joints": [names, base to tip],
"random": N, "seed": S}. Draws N joint vectors uniformly within pinocchio's own joint limits
(read from the URDF by pinocchio's parser, not ours), plus the zero vector first, and prints
{"configs": [[q...]], "positions": [[x, y, z]], "rotations": [[[r00, r01, r02], ...]]} with
the pose of tip_link in the frame of base_link (every joint not named stays at its neutral
position, which for these arms is 0).
"""
import json
import sys

import numpy as np
import pinocchio as pin

spec = json.load(open(sys.argv[1]))
model = pin.buildModelFromUrdf(spec["urdf"])
data = model.createData()
# BODY frames: a link and a joint may share a name (SO-100's link and joint "gripper").
base = model.getFrameId(spec["base_link"], pin.FrameType.BODY)
tip = model.getFrameId(spec["tip_link"], pin.FrameType.BODY)
if base >= model.nframes or tip >= model.nframes:
    raise SystemExit(f"no frame {spec['base_link']} or {spec['tip_link']} in {spec['urdf']}")
idx, lower, upper = [], [], []
for name in spec["joints"]:
    jid = model.getJointId(name)
    if jid >= model.njoints:
        raise SystemExit(f"no joint {name} in {spec['urdf']}")
    j = model.joints[jid]
    if j.nq != 1:
        raise SystemExit(f"joint {name} has nq = {j.nq}; only 1-DoF joints are compared")
    idx.append(j.idx_q)
    lower.append(model.lowerPositionLimit[j.idx_q])
    upper.append(model.upperPositionLimit[j.idx_q])
rng = np.random.default_rng(spec["seed"])
configs = [np.zeros(len(idx))]
for _ in range(spec["random"]):
    configs.append(rng.uniform(lower, upper))
positions, rotations = [], []
for qj in configs:
    q = pin.neutral(model)
    q[idx] = qj
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    rel = data.oMf[base].inverse() * data.oMf[tip]
    positions.append(rel.translation.tolist())
    rotations.append(rel.rotation.tolist())
print(json.dumps({
    "pinocchio": pin.__version__,
    "configs": [c.tolist() for c in configs],
    "positions": positions,
    "rotations": rotations,
}))
