"""The task library shipped with ksyn, installed as the package `ksyn_tasks`.

This folder is the user-facing task library of the repository (task files, `lib/`, `cells/`); the
wheel installs it as package data of `ksyn_tasks` so that `ksyn run mount_bulb` finds it anywhere.
Find it from code with `ksyn_runtime.paths.shipped_tasks()`.
"""
