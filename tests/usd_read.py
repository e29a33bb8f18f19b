"""Opens wavedb's USD stages with Pixar's USD library and prints what it finds, as JSON.

Usage: python usd_read.py STAGE.usda [...]

For each stage, one JSON object on its own line: the stage's up axis, metres per unit, time
codes per second, start and end codes, the surface prim's type and the time samples of its
`points`, and for every sample the counts of points, normals and faces, the normals'
interpolation, the first and last point, and the sum of the face vertex counts; the tank
prim's type and purpose; and every warning or error USD reported while composing the stage
(its value clips among them). `tests/usd.rs` runs this and checks the figures. Needs the
`usd-core` package from PyPI.
"""

import json
import sys

from pxr import Tf, Usd, UsdGeom


def main():
    for path in sys.argv[1:]:
        mark = Tf.Error.Mark()
        stage = Usd.Stage.Open(path)
        surface = UsdGeom.Mesh(stage.GetPrimAtPath("/water/surface"))
        points = surface.GetPointsAttr()
        samples = []
        for t in points.GetTimeSamples():
            pts = points.Get(t)
            normals = surface.GetNormalsAttr().Get(t)
            counts = surface.GetFaceVertexCountsAttr().Get(t)
            indices = surface.GetFaceVertexIndicesAttr().Get(t)
            samples.append(
                {
                    "time": t,
                    "points": len(pts),
                    "normals": len(normals),
                    "faces": len(counts),
                    "corners": sum(counts),
                    "indices": len(indices),
                    "first": list(pts[0]) if len(pts) else None,
                    "last": list(pts[-1]) if len(pts) else None,
                }
            )
        tank = stage.GetPrimAtPath("/water/tank")
        out = {
            "stage": path,
            "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
            "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
            "codes_per_second": stage.GetTimeCodesPerSecond(),
            "start": stage.GetStartTimeCode(),
            "end": stage.GetEndTimeCode(),
            "surface_type": str(surface.GetPrim().GetTypeName()),
            "interpolation": str(surface.GetNormalsInterpolation()),
            "samples": samples,
            "tank_type": str(tank.GetTypeName()),
            "tank_purpose": str(UsdGeom.Imageable(tank).GetPurposeAttr().Get()),
        }
        out["errors"] = [str(e) for e in mark.GetErrors()]
        print(json.dumps(out))


if __name__ == "__main__":
    main()
