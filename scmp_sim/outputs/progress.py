"""The progress bar of a run: a tqdm bar on stderr over the planning steps (a bus subscriber)."""

from __future__ import annotations

import sys

from tqdm import tqdm


class Progress:
    """One bar step per planning step, with the time, accumulated risk and camera mode."""

    def __init__(self, total: int, desc: str, enabled: bool = True) -> None:
        self.bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, disable=not enabled, leave=False,
                        dynamic_ncols=True)

    def on_event(self, ev) -> None:
        if ev.kind == "step":
            self.bar.update(1)
            self.bar.set_postfix_str(f"t {ev.t:.0f} s, PR {ev.risk_total:.2f}, {ev.camera_mode}", refresh=False)
        elif ev.kind == "run_ended":
            self.bar.close()

    def close(self) -> None:
        self.bar.close()
