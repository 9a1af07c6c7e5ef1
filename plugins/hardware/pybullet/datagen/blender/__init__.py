"""The photoreal renderer of ``cell datagen --renderer blender``: Blender's Cycles path tracer,
on the CPU by default, through Blender's Python module ``bpy`` (the ``photoreal`` extra).

The simulated cell builds, settles and annotates every scene exactly as for the TinyRenderer;
this package re-shoots the same scene — the blocks' catalogue meshes at their settled poses, the
support plane, the floor, the camera with the datagen intrinsics and pose — with physically based
materials and randomised lights, and returns the colour image, the depth along the camera axis
and an object-index pass. Modules: :mod:`.runtime` (importing bpy, quiet output, a fresh
scene), :mod:`.scene` (what is rendered, as plain data), :mod:`.camera` (OpenCV intrinsics and
pose → Blender camera), :mod:`.materials`, :mod:`.lighting`, :mod:`.build` (the bpy objects),
:mod:`.passes` (render and read the passes back) and :mod:`.renderer` (one image).
"""
