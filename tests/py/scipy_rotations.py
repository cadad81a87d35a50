"""Computes rotation matrices with scipy for the cases in a JSON file (argv[1]); prints them.

The e2e test `rotation_scipy` checks our conventions (Euler strings, quaternion orders,
rotation vectors) against scipy's Rotation, the reference the sources' own code uses.
"""
import json
import sys

from scipy.spatial.transform import Rotation

cases = json.load(open(sys.argv[1]))
out = []
for c in cases:
    if c["kind"] == "euler":
        r = Rotation.from_euler(c["convention"], c["values"])
    elif c["kind"] == "quat_xyzw":
        r = Rotation.from_quat(c["values"])
    elif c["kind"] == "quat_wxyz":
        r = Rotation.from_quat(c["values"], scalar_first=True)
    elif c["kind"] == "rotvec":
        r = Rotation.from_rotvec(c["values"])
    else:
        raise SystemExit(f"unknown case kind {c['kind']}")
    out.append(r.as_matrix().tolist())
print(json.dumps(out))
