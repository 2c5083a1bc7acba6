"""The maths: control vectors, the fold check, pixel grids and the float64 reference.

Import rule: nothing here imports moderngl, glfw or Pillow, or reads or writes files.
"""
