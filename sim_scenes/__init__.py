"""Simulated split of CoQuad-Ref: procedural rooms, quadrupeds and rendering in MuJoCo.

MuJoCo binds its OpenGL backend when it is first imported, so the headless backend (EGL, else
OSMesa) is chosen here, before any module of this package can import mujoco, unless the user set
MUJOCO_GL or mujoco is already loaded.
"""

import os as _os
import sys as _sys

if not _os.environ.get("MUJOCO_GL") and "mujoco" not in _sys.modules:
    from sim_scenes.render import RenderError as _RenderError, select_gl_backend as _select

    try:
        _select()
    except _RenderError:
        pass  # physics still works; rendering will raise the clear error when it is asked for
