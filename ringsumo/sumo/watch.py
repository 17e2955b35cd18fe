"""``ringsumo watch``: the scenario in sumo-gui, driven through TraCI by the very coupling ``validate`` runs
through libsumo (ringsumo.sumo.runner.SumoRing): the same AV placement, controller and parameters, the same
trajectories to the bit. The humans are coloured by speed, the AVs red once their controller takes over.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimulationError
from ..ring import RingSystem, resolve_params, warmup
from ..scenario import Scenario
from . import netgen
from .runner import SumoRing, SumoStartError, exit_status, telling_line

_log = logging.getLogger(__name__)

VIEW = "View #0"  # sumo-gui's first (only) view
SPEED_RANGE = (0.0, 25.0)  # colour scale [m/s], the figures' and the GIF's (ringsumo.animate)
# viridis, as in ringsumo.animate: the figures' RdYlGn starts at the red the AVs are drawn in
CMAP = "viridis"
COLOUR_BINS = 32  # speeds are coloured in bins: a vehicle is recoloured only when its bin changes (cheap)
WINDOW = (900, 900)  # [px] sumo-gui's window and the screenshot
MARGIN = 1.15  # the view spans the ring's diameter times this
# cars drawn bigger than they are (2 m on a ring of some 300 m across): visible, still apart at the jam's gaps
VEHICLE_EXAGGERATION = 3.0
SETTINGS = f"""<viewsettings>
    <scheme name="ringsumo">
        <background backgroundColor="white" showGrid="0"/>
        <vehicles vehicleMode="0" vehicleQuality="2" vehicle_exaggeration="{VEHICLE_EXAGGERATION}"/>
        <legend showSizeLegend="1"/>
    </scheme>
</viewsettings>
"""
DISPLAY_HINT = "sumo-gui needs a display: run under xvfb-run (xvfb-run -a ringsumo watch ...) or on a desktop"


def end_steps(sc: Scenario, end_s: float | None) -> int:
    """Steps to run: ``end_s`` seconds of simulated time (default: warm-up and horizon)."""
    total = sc.warmup_steps + sc.horizon_steps
    if end_s is None:
        return total
    if not (end_s > 0):  # also NaN
        raise ConfigError("end", f"must be > 0 seconds (got {end_s!r})")
    steps = int(round(end_s / sc.dt))
    if steps < 1 or abs(steps * sc.dt - end_s) > 1e-9 * max(1.0, end_s):
        raise ConfigError("end", f"must be a multiple of the step dt = {sc.dt:g} s (got {end_s!r})")
    if steps > total:
        # the routes are written for warm-up and horizon: longer, and the vehicles would run out of road
        raise ConfigError(
            "end",
            f"must be at most warm-up + horizon = {total * sc.dt:g} s (got {end_s!r}); "
            f"lengthen the run with --set horizon_steps=N",
        )
    return steps


def check_screenshot(path) -> Path | None:
    if path is None:
        return None
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ConfigError("screenshot", f"must name a .png file (got {path.name})")
    if path.exists():
        raise ConfigError("screenshot", f"{path} exists; choose a new file name (or remove it)")
    if not path.parent.is_dir():
        raise ConfigError("screenshot", f"{path.parent} is not a directory")
    return path


def check_display() -> str:
    # exit 2 (ConfigError), not 1: nothing ran and nothing about the scenario is wrong; as with a bad option, the
    # fix is in how the command is started (under xvfb-run or on a desktop)
    display = os.environ.get("DISPLAY", "")
    if not display:
        raise ConfigError("display", f"DISPLAY is not set; {DISPLAY_HINT}")
    return display


def place_screenshot(tmp: str, shot: Path):
    """Move the screenshot sumo-gui wrote under a temporary name to ``shot``, never over an existing file."""
    if not os.path.exists(tmp) or os.path.getsize(tmp) == 0:
        raise SimulationError(f"sumo-gui did not write the screenshot {shot}")
    # (no chmod: sumo-gui created the file itself, with the mode the umask gives any new file)
    try:
        os.link(tmp, shot)  # unlike a rename, fails if the name was taken meanwhile
    except FileExistsError:
        raise ConfigError("screenshot", f"{shot} appeared during the run; not overwritten") from None
    except OSError:  # a file system without hard links: a rename, after the check before the run
        os.replace(tmp, shot)


class SpeedColours:
    """Colours the vehicles sumo-gui shows by speed, skipping the AVs once under control (they stay red).
    Only the vehicles whose speed bin changed are recoloured: a few TraCI calls a step, not n."""

    def __init__(self, ls, ids, av_idx, warmup_steps: int, controlled: bool):
        from matplotlib import colormaps

        cmap = colormaps[CMAP]
        self.table = [
            tuple(int(round(255 * c)) for c in cmap(k / (COLOUR_BINS - 1))[:3]) + (255,) for k in range(COLOUR_BINS)
        ]
        self.ls, self.ids = ls, ids
        self.av = np.asarray(av_idx, dtype=int) if controlled else np.zeros(0, dtype=int)
        self.warmup_steps = warmup_steps
        self.bins = np.full(len(ids), -1)
        self.t = 0

    def __call__(self, t: int, x, v):
        self.t = t
        lo, hi = SPEED_RANGE
        bins = np.clip(((np.asarray(v) - lo) / (hi - lo) * (COLOUR_BINS - 1)).round(), 0, COLOUR_BINS - 1).astype(int)
        if t >= self.warmup_steps:  # the runner has coloured the AVs: leave them
            bins[self.av] = self.bins[self.av]
        for i in np.flatnonzero(bins != self.bins):
            self.ls.vehicle.setColor(self.ids[i], self.table[bins[i]])
        self.bins = bins


def gui_options(folder, shot) -> list[str]:
    """sumo-gui's options: its view settings (written into ``folder``), the window's size, and with a
    screenshot wanted, quit at the end."""
    settings = folder / "gui-settings.xml"
    settings.write_text(SETTINGS)
    options = [
        "--start",  # sumo-gui waits for its play button otherwise, before it answers TraCI
        "--gui-settings-file",
        str(settings),
        "--window-size",
        f"{WINDOW[0]},{WINDOW[1]}",
    ]
    return options + (["--quit-on-end", "true"] if shot is not None else [])


def request_screenshot(ls, shot) -> str:
    """Ask sumo-gui for its view as a temporary file beside ``shot`` (the caller moves it in place once the
    window has closed); returns that file's name."""
    fd, shot_tmp = tempfile.mkstemp(dir=shot.parent, prefix=f".{shot.name}.", suffix=".tmp.png")
    os.close(fd)
    os.unlink(shot_tmp)  # SUMO writes the file itself
    ls.gui.screenshot(VIEW, shot_tmp)  # at the view's own size: a round ring
    ls.simulationStep()  # sumo-gui takes the screenshot when it draws the next step
    return shot_tmp


def watch(
    sc: Scenario,
    controller: str,
    params,
    end_s: float | None = None,
    screenshot=None,
) -> dict:
    """Run the scenario in sumo-gui for ``end_s`` seconds of simulated time (default: warm-up and horizon).

    With ``screenshot`` (a new .png): save sumo-gui's view at the end and quit. Without: leave the window open at
    the end and return once the user has closed it. Returns what ran: steps, wall time, SUMO's summary."""
    steps = end_steps(sc, end_s)
    shot = check_screenshot(screenshot)
    display = check_display()
    params = resolve_params(sc, controller, params)
    av_idx = warmup(sc).av_idx  # where the AVs go: the internal warm-up decides, as in validate
    system = RingSystem.from_scenario(sc, controller, av_idx)
    w = min(sc.warmup_steps, steps)
    import traci

    with tempfile.TemporaryDirectory(prefix="ringsumo-watch-") as tmp:
        d = netgen.write_scenario_files(sc, tmp, "sumo")["sumocfg"].parent
        ring = SumoRing(sc, d, "subscriptions", gui_options(d, shot), module=traci, binary=netgen.binary("sumo-gui"))
        colours = None
        shot_tmp = None
        t0 = time.perf_counter()
        try:
            with ring:
                ls = ring.ls
                (x0, y0), (x1, y1) = ls.simulation.getNetBoundary()
                cx, cy, r = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * MARGIN * max(x1 - x0, y1 - y0)
                ls.gui.setBoundary(VIEW, cx - r, cy - r, cx + r, cy + r)
                colours = SpeedColours(ls, ring.ids, av_idx, w, system.has_controller)
                run = ring.run(system, params, av_idx, w, steps - w, on_step=colours)
                if shot is not None:
                    shot_tmp = request_screenshot(ls, shot)
                else:
                    _log.info(f"ringsumo watch: the run ended at t = {steps * sc.dt:g} s; close the SUMO window")
            # the context's exit waited for sumo-gui to quit: the screenshot is complete
            if shot is not None and shot_tmp is not None:
                place_screenshot(shot_tmp, shot)
        except SumoStartError as e:
            if "display" in e.output.lower():
                raise ConfigError("display", f"sumo-gui cannot open the display {display}; {DISPLAY_HINT}") from None
            raise
        except traci.FatalTraCIError:
            t = colours.t if colours is not None else 0
            status = ring.process.returncode if ring.process is not None else None
            if status == 0 and shot is None:  # the user closed the window: they have seen enough
                return {"steps": t, "closed_at_s": t * sc.dt, "wall_s": time.perf_counter() - t0}
            said = telling_line(ring.output())
            raise SimulationError(
                f"sumo-gui ended at t = {t * sc.dt:g} s ({exit_status(status)})" + (f": {said}" if said else "")
            ) from None
        finally:
            if shot_tmp is not None and os.path.exists(shot_tmp):
                os.unlink(shot_tmp)
    wall = time.perf_counter() - t0
    v = run.v[w:] if steps > w else run.v
    return {
        "steps": steps,
        "simulated_s": steps * sc.dt,
        "wall_s": wall,
        "av_indices": [int(i) for i in av_idx],
        "mean_speed": float(v.mean()),
        "collisions": run.collisions,
        "teleports": run.teleports,
        "screenshot": str(shot) if shot is not None else None,
        "run": run,
    }
