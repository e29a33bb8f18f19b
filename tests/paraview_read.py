"""Opens ParaView collections (`.pvd`) with ParaView itself and prints what it reads, as JSON.

Usage: pvbatch paraview_read.py COLLECTION.pvd [...]

For each collection, one JSON object on its own line: the reader ParaView chose, its time
steps, and for each step the data set type, point and cell counts. `tests/paraview.rs` runs
this and checks the figures. Needs ParaView's `pvbatch` (Debian: `paraview` and
`python3-paraview`).
"""

import json
import sys

from paraview.simple import OpenDataFile


def main():
    for path in sys.argv[1:]:
        reader = OpenDataFile(path)
        steps = []
        for t in reader.TimestepValues:
            reader.UpdatePipeline(t)
            info = reader.GetDataInformation()
            steps.append(
                {
                    "time": t,
                    "type": info.DataInformation.GetDataSetTypeAsString(),
                    "points": info.GetNumberOfPoints(),
                    "cells": info.GetNumberOfCells(),
                }
            )
        print(json.dumps({"collection": path, "reader": type(reader).__name__, "steps": steps}))


if __name__ == "__main__":
    main()
