"""The applications built on the library: the command line and the preview window.

Import rule: apps may use every other subpackage; no library module imports from here.
"""
