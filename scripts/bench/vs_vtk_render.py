#!/usr/bin/python3
"""VTK 9.1 side of scripts/bench/vs_vtk: renders the brain turntable of docs/performance.md
("The comparison scene") with vtkFixedPointVolumeRayCastMapper (CPU, 2 threads, 0.25 mm samples, no shading) and prints
one line per frame "frame,seconds"; writes frame 0 to the PNG given. With "shade" after the PNG,
the volume is shaded (vtkVolumeProperty::ShadeOn with its default coefficients, ambient 0.1,
diffuse 0.7, specular 0.2, power 10, set explicitly; the renderer's automatic headlight,
two-sided lighting), as Tessera's [shading] defaults are.
Usage: vs_vtk_render.py RAW TF_JSON FRAMES WIDTH HEIGHT OUT.png [shade]"""
import json
import math
import sys
import time

import vtk
from vtk.util import numpy_support  # noqa: F401  (numpy bridge availability)

raw, tf_path, frames, width, height, out_png = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), sys.argv[6]
shade = len(sys.argv) > 7 and sys.argv[7] == "shade"
dims = (301, 370, 316)
spacing = 0.5

reader = vtk.vtkImageReader2()
reader.SetFileName(raw)
reader.SetDataScalarTypeToUnsignedChar()
reader.SetNumberOfScalarComponents(1)
reader.SetDataExtent(0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1)
reader.SetDataSpacing(spacing, spacing, spacing)
reader.SetDataOrigin(0, 0, 0)
reader.SetFileDimensionality(3)
reader.FileLowerLeftOn()  # voxel j grows with y (the default flips the y axis)
reader.SetDataByteOrderToLittleEndian()
reader.Update()

tf = json.load(open(tf_path))
if isinstance(tf, list):
    tf = tf[0]
color = vtk.vtkColorTransferFunction()
opacity = vtk.vtkPiecewiseFunction()
if "RGBPoints" in tf:
    p = tf["RGBPoints"]
    for i in range(0, len(p), 4):
        color.AddRGBPoint(p[i], p[i + 1], p[i + 2], p[i + 3])
    p = tf["Points"]
    for i in range(0, len(p), 4):
        opacity.AddPoint(p[i], p[i + 1])
else:
    for x, r, g, b, a in tf["points"]:
        color.AddRGBPoint(x, r, g, b)
        opacity.AddPoint(x, a)

prop = vtk.vtkVolumeProperty()
prop.SetColor(color)
prop.SetScalarOpacity(opacity)
prop.SetScalarOpacityUnitDistance(spacing)
prop.SetInterpolationTypeToLinear()
if shade:
    prop.ShadeOn()
    prop.SetAmbient(0.1)
    prop.SetDiffuse(0.7)
    prop.SetSpecular(0.2)
    prop.SetSpecularPower(10.0)
else:
    prop.ShadeOff()

mapper = vtk.vtkFixedPointVolumeRayCastMapper()
mapper.SetInputConnection(reader.GetOutputPort())
mapper.SetNumberOfThreads(2)
mapper.SetAutoAdjustSampleDistances(0)
mapper.SetSampleDistance(0.25)
mapper.SetImageSampleDistance(1)

volume = vtk.vtkVolume()
volume.SetMapper(mapper)
volume.SetProperty(prop)

renderer = vtk.vtkRenderer()
renderer.AddVolume(volume)
if shade:
    # VTK's automatic light is a headlight with ambient colour (0, 0, 0), which silences the
    # property's ambient coefficient; this one is the same headlight with white ambient light,
    # the model Tessera's [shading] follows (docs/render.md, "Shading").
    light = vtk.vtkLight()
    light.SetLightTypeToHeadlight()
    light.SetAmbientColor(1, 1, 1)
    renderer.AddLight(light)
renderer.SetBackground(0, 0, 0)
window = vtk.vtkRenderWindow()
window.SetSize(width, height)
window.SetOffScreenRendering(1)
window.AddRenderer(renderer)

bounds = [0, (dims[0] - 1) * spacing, 0, (dims[1] - 1) * spacing, 0, (dims[2] - 1) * spacing]
c = [(bounds[1]) / 2, (bounds[3]) / 2, (bounds[5]) / 2]
R = 0.5 * math.sqrt(bounds[1] ** 2 + bounds[3] ** 2 + bounds[5] ** 2)
d = R / math.sin(math.radians(15))
e = math.radians(20)
camera = renderer.GetActiveCamera()
camera.SetViewAngle(30)
camera.SetFocalPoint(*c)
camera.SetViewUp(0, 0, 1)
for f in range(frames):
    a = 2 * math.pi * f / frames
    camera.SetPosition(c[0] + d * math.cos(e) * math.cos(a), c[1] + d * math.cos(e) * math.sin(a), c[2] + d * math.sin(e))
    camera.SetViewUp(0, 0, 1)
    renderer.ResetCameraClippingRange()
    start = time.perf_counter()
    window.Render()
    seconds = time.perf_counter() - start
    print(f"{f},{seconds:.4f}", flush=True)
    if f == 0:
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(window)
        grab.ReadFrontBufferOff()
        grab.Update()
        writer = vtk.vtkPNGWriter()
        writer.SetFileName(out_png)
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()
