"""Reads wavedb's ParaView exports with VTK's own readers and prints what they found, as JSON.

Usage: python vtk_read.py COLLECTION.pvd [...]

For each `.pvd` collection (parsed as XML: the collection format is ParaView's, and VTK has
no reader of its own for it), every listed data set is read with VTK's XML reader for its
extension (`.vtu`, `.vti`, `.vtp`; ParaView's collection reader opens nothing else, so any
other file is an error). One JSON object per collection is printed on its own line: the
collection's path and a list of data sets, each with its timestep, file, the `type` its
`VTKFile` element declares, the VTK class read, the point and cell counts, the bounds, the point arrays (components, tuples,
range; for `kind` the count of each value) and the number of errors the reader reported;
for images also the dimensions, spacing and the trapezoidal integral of the first array,
for polygon meshes the boundary and non-manifold edges (0 for a closed surface) and the
enclosed volume. `tests/vtk.rs` runs this and checks the figures. Needs the `vtk` package
from PyPI.
"""

import json
import os
import re
import sys
import xml.etree.ElementTree as ET

import vtk

READERS = {
    ".vtu": vtk.vtkXMLUnstructuredGridReader,
    ".vti": vtk.vtkXMLImageDataReader,
    ".vtp": vtk.vtkXMLPolyDataReader,
}


def open_edges(mesh):
    edges = vtk.vtkFeatureEdges()
    edges.SetInputData(mesh)
    edges.BoundaryEdgesOn()
    edges.NonManifoldEdgesOn()
    edges.FeatureEdgesOff()
    edges.ManifoldEdgesOff()
    edges.Update()
    return edges.GetOutput().GetNumberOfCells()


def volume(mesh):
    tri = vtk.vtkTriangleFilter()
    tri.SetInputData(mesh)
    tri.Update()
    mass = vtk.vtkMassProperties()
    mass.SetInputData(tri.GetOutput())
    mass.Update()
    return mass.GetVolume()


def trapezoid(image, array):
    """The trapezoidal-rule integral of a 2D image's point array over its extent."""
    nx, ny, _ = image.GetDimensions()
    dx, dy, _ = image.GetSpacing()
    total = 0.0
    for j in range(ny):
        wy = 0.5 if j in (0, ny - 1) else 1.0
        for i in range(nx):
            wx = 0.5 if i in (0, nx - 1) else 1.0
            total += wx * wy * array.GetValue(j * nx + i)
    return total * dx * dy


def vtk_file_type(path):
    """The `type` of the file's `VTKFile` element, or None when it is no VTK XML file."""
    with open(path, "rb") as f:
        head = f.read(512).decode("latin-1")
    match = re.search(r'<VTKFile type="([A-Za-z]+)"', head)
    return match.group(1) if head.startswith("<?xml") and match else None


def read(path):
    ext = os.path.splitext(path)[1]
    if ext not in READERS:
        sys.exit(f"{path}: a collection may list VTK XML data sets only, not {ext}")
    reader = READERS[ext]()
    errors = []
    reader.AddObserver("ErrorEvent", lambda obj, event: errors.append(event))
    reader.SetFileName(path)
    reader.Update()
    data = reader.GetOutput()
    point_data = data.GetPointData()
    arrays = {}
    for i in range(point_data.GetNumberOfArrays()):
        a = point_data.GetArray(i)
        lo, hi = a.GetRange(-1) if a.GetNumberOfComponents() > 1 else a.GetRange(0)
        arrays[a.GetName()] = {
            "components": a.GetNumberOfComponents(),
            "tuples": a.GetNumberOfTuples(),
            "min": lo,
            "max": hi,
        }
        if a.GetName() == "kind":
            counts = {}
            for k in range(a.GetNumberOfTuples()):
                v = str(int(a.GetValue(k)))
                counts[v] = counts.get(v, 0) + 1
            arrays["kind"]["counts"] = counts
    out = {
        "type": vtk_file_type(path),
        "class": data.GetClassName(),
        "points": data.GetNumberOfPoints(),
        "cells": data.GetNumberOfCells(),
        "bounds": list(data.GetBounds()),
        "arrays": arrays,
        "errors": len(errors),
    }
    if isinstance(data, vtk.vtkPolyData) and data.GetNumberOfCells() > 0:
        out["open_edges"] = open_edges(data)
        out["volume"] = volume(data)
    if isinstance(data, vtk.vtkImageData):
        out["dimensions"] = list(data.GetDimensions())
        out["spacing"] = list(data.GetSpacing())
        out["integral"] = trapezoid(data, point_data.GetArray(0))
    return out


def main():
    vtk.vtkObject.GlobalWarningDisplayOff()
    for pvd in sys.argv[1:]:
        base = os.path.dirname(pvd)
        sets = []
        for ds in ET.parse(pvd).getroot().iter("DataSet"):
            entry = {"timestep": float(ds.get("timestep")), "file": ds.get("file")}
            entry.update(read(os.path.join(base, ds.get("file"))))
            sets.append(entry)
        print(json.dumps({"collection": pvd, "sets": sets}))


if __name__ == "__main__":
    main()
