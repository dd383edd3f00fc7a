"""Simulated split of CoQuad-Ref: procedural rooms, quadrupeds and rendering in MuJoCo.

MuJoCo binds its OpenGL backend when it is first imported, so the headless backend (EGL, else
OSMesa) must be chosen before anything imports mujoco, unless the user set MUJOCO_GL or mujoco is
already loaded. Importing this package does not probe (that costs a second, and `coquad --help`
imports it): it puts a finder in front of the import system that chooses the backend
(`sim_scenes.render.select_gl_backend`) the first time anything looks for mujoco. The modules
here import mujoco through `sim_scenes.render.mujoco_module()`, which does the same explicitly.
"""

import os as _os
import sys as _sys


class _ChooseGLBackendFirst:
    """A meta-path finder that finds nothing: on the first look-up of mujoco it chooses the GL
    backend and lets the ordinary finders import mujoco; after that it only says no. (It stays in
    `sys.meta_path`: removing it while the import system walks that list would skip a finder.)"""

    done = False

    def find_spec(self, name, path=None, target=None):
        if name == "mujoco" and not self.done:
            self.done = True
            try:
                from sim_scenes import render

                if not render._choosing:  # else select_gl_backend itself is looking mujoco up
                    render.select_gl_backend()
            except Exception:  # no backend or no mujoco: physics still works; rendering will say what is missing
                pass
        return None


if not _os.environ.get("MUJOCO_GL") and "mujoco" not in _sys.modules:
    _sys.meta_path.insert(0, _ChooseGLBackendFirst())
