#!/usr/bin/python3
"""psnr.py A.png B.png: PSNR (dB) between two 8-bit RGB images of the same size, read with VTK."""
import math
import sys

import vtk
from vtk.util.numpy_support import vtk_to_numpy


def load(path):
    r = vtk.vtkPNGReader()
    r.SetFileName(path)
    r.Update()
    img = r.GetOutput()
    w, h, _ = img.GetDimensions()
    a = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3].astype(float)
    return a


a, b = load(sys.argv[1]), load(sys.argv[2])
if a.shape != b.shape:
    sys.exit(f"sizes differ: {a.shape} vs {b.shape}")
mse = ((a - b) ** 2).mean()
print("inf" if mse == 0 else f"{10 * math.log10(255 ** 2 / mse):.2f}")
