"""An X display for Drake's RenderEngineGl: the environment's, or a private Xvfb started once.

RenderEngineGl needs GLX, so a headless machine needs a virtual X server. :func:`ensure_display`
returns ``$DISPLAY`` when it is set; otherwise it starts ``Xvfb`` (Debian package ``xvfb``,
which ``make setup`` installs) on a free display number, exports ``DISPLAY`` for this process and
the processes it starts; the server gets SIGTERM when this process ends, however it ends (not
earlier, at exit handlers: the GL contexts still open then would lose their server).

:func:`set_software_render_threads` sizes Mesa's software rasteriser (llvmpipe), which draws the
camera's images on a machine without a GPU.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess

from drake_dock.util.lifetime import die_with_parent

_started: subprocess.Popen | None = None


class DisplayError(RuntimeError):
    """No X display and none can be started."""


# llvmpipe threads per available core. Measured on a 2-core VM (whole `drake-dock dock` of
# diagrams/sim.yaml, interleaved runs): Mesa's default of one thread per core ran the loop at
# 1.30-1.37 of real time, 3 threads at 1.31-1.43, 4 at 1.39-1.47, 6 and 8 no better than 4. A frame
# drawn alone costs the same with 2 or 4 threads; the gain is in the loop, where the perception
# workers share the cores with the renderer.
RENDER_THREADS_PER_CORE = 2


def set_software_render_threads() -> None:
    """Give llvmpipe RENDER_THREADS_PER_CORE threads per available core (``LP_NUM_THREADS``),
    unless the environment already sets it. Mesa reads it when a process makes its first GL
    context, so call this before; a hardware GL driver ignores it."""
    cores = len(os.sched_getaffinity(0))
    os.environ.setdefault("LP_NUM_THREADS", str(min(RENDER_THREADS_PER_CORE * cores, 32)))


def ensure_display(timeout_s: float = 10.0) -> str:
    """The X display to render on (``:N``), starting a private Xvfb if there is none."""
    global _started
    if os.environ.get("DISPLAY"):
        return os.environ["DISPLAY"]
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise DisplayError(
            "camera.renderer 'gl' needs an X display: DISPLAY is not set and Xvfb is not "
            "installed (run `make setup`, or `apt-get install xvfb`), or use renderer: vtk"
        )
    read_fd, write_fd = os.pipe()
    _started = subprocess.Popen(
        [xvfb, "-displayfd", str(write_fd), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        pass_fds=(write_fd,),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=die_with_parent,
    )
    os.close(write_fd)
    number = b""
    try:
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read_fd], [], [], timeout_s)
            chunk = os.read(read_fd, 16) if ready else b""
            if not chunk:
                break
            number += chunk
    finally:
        os.close(read_fd)
    if not number.strip().isdigit():
        _started.terminate()
        raise DisplayError(f"Xvfb did not report a display within {timeout_s:.0f} s")
    os.environ["DISPLAY"] = f":{number.decode().strip()}"
    return os.environ["DISPLAY"]
