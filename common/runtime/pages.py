"""What a browser page may send to the master, and the bounds on it (``browser_server``).

One connected page is a ``Page``.  Its commands are JSON objects ``{"t": kind, ...}``:

=========  ======================  ==================================================
kind       fields                  effect
=========  ======================  ==================================================
beat       (none)                  the page is alive (it sends one every 250 ms)
grab       (none)                  a drag starts: its anchor is the hand's goal now
drag       d: [dx, dy, dz] m       the pointer's target is the anchor + d (base frame)
release    (none)                  the drag ends; the hand holds its goal
nudge      d: [dx, dy, dz] m       keyboard, wheel, gamepad: the target moves by d
let_go     (none)                  the hand lets go (rests where the tip is)
clutch     on: true | false        the clutch pressed or released
gain       v: 0..1                 the feedback gain
=========  ======================  ==================================================

Bounds: at most ``rate_hz`` commands a second (a token bucket, ``burst`` deep; the rest
are dropped and counted), a drag at most ``max_drag_m`` from its anchor and a nudge at
most ``max_nudge_m`` (further is a jump: the hand lets go), numbers finite (a NaN, sent
by a page as null, lets the hand go).  The hand's own bounds (its glide speed, its reach,
the workspace) are the backend's (``common.hal.browser``).
"""

from __future__ import annotations

from typing import Any

import json
import math
from dataclasses import asdict, dataclass

KINDS = frozenset(("beat", "grab", "drag", "release", "nudge", "let_go", "clutch", "gain"))


@dataclass(frozen=True)
class PageRules:
    rate_hz: float = 120.0      # commands a second, sustained
    burst: float = 60.0         # commands at once
    max_drag_m: float = 0.4     # a drag this far from its anchor is a jump
    max_nudge_m: float = 0.02   # one nudge at most this far
    tell_every_s: float = 1.0   # a refused command is answered at most this often

    def as_dict(self) -> dict:
        return asdict(self)


def _vector(v) -> tuple[float, float, float] | None:
    """Three finite numbers, or None (a page's NaN arrives as null)."""
    if not isinstance(v, list) or len(v) != 3:
        return None
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
        return None
    return (float(v[0]), float(v[1]), float(v[2]))


class Page:
    """One connected page: its token bucket, its drag's anchor, when it was last heard."""

    def __init__(self, ws, rules: PageRules, now: float) -> None:
        self.ws = ws
        self.rules = rules
        self.tokens = rules.burst
        self.t_tokens = now
        self.last_heard = now
        self.heard = False  # no command yet
        self.silent = False
        self.anchor: tuple[float, float, float] | None = None
        self._next_tell = 0.0

    def may_tell(self, now: float) -> bool:
        if now < self._next_tell:
            return False
        self._next_tell = now + self.rules.tell_every_s
        return True

    def admit(self, raw, now: float) -> tuple[str, Any]:
        """("ok", message) or (reason, text): rate_limited, malformed, non-finite."""
        r = self.rules
        self.tokens = min(r.burst, self.tokens + (now - self.t_tokens) * r.rate_hz)
        self.t_tokens = now
        if self.tokens < 1.0:
            return "rate_limited", "too many commands"
        self.tokens -= 1.0
        self.last_heard = now
        self.heard = True
        self.silent = False
        try:
            msg = json.loads(raw, parse_constant=lambda c: math.nan)
        except (ValueError, TypeError):
            return "malformed", "not JSON"
        if not isinstance(msg, dict) or msg.get("t") not in KINDS:
            return "malformed", f"unknown command {str(msg)[:40]!r}"
        kind = msg["t"]
        if kind in ("drag", "nudge") and _vector(msg.get("d")) is None:
            return "non-finite", f"{kind}: d must be three finite numbers (m)"
        if kind == "gain":
            v = msg.get("v")
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 1):
                return "malformed", "gain: v must be a number in [0, 1]"
        if kind == "clutch" and not isinstance(msg.get("on"), bool):
            return "malformed", "clutch: on must be true or false"
        return "ok", msg

    def apply(self, msg: dict, device, now: float) -> str | None:
        """Carry out an admitted command on the master's device (the clutch layer around the
        backend); None, or why it was not done."""
        kind = msg["t"]
        inner = getattr(device, "inner", device)
        if kind == "beat":
            return None
        if kind == "clutch":
            if not hasattr(device, "set_clutch"):
                return "this master has no clutch layer"
            device.set_clutch(msg["on"])
            return None
        if kind == "gain":
            if not hasattr(device, "set_feedback_gain"):
                return "this master has no feedback-gain layer"
            device.set_feedback_gain(float(msg["v"]))
            return None
        if not hasattr(inner, "set_target"):
            return f"the {device.name} backend is not driven from the page (it watches; clutch and gain work)"
        if kind == "grab":
            self.anchor = inner.goal
            return None
        if kind == "release":
            self.anchor = None
            return None
        if kind == "let_go":
            self.anchor = None
            inner.let_go("page")
            return None
        d = _vector(msg["d"])
        assert d is not None  # (admit checked it)
        if kind == "drag":
            if self.anchor is None:  # (its grab lost: anchored so that the goal stays where it is)
                g = inner.goal
                self.anchor = (g[0] - d[0], g[1] - d[1], g[2] - d[2])
            if math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) > self.rules.max_drag_m:
                self.anchor = None
                inner.let_go("jump")
                return "jump: the drag went too far at once; the hand let go"
            a = self.anchor
            why = inner.set_target((a[0] + d[0], a[1] + d[1], a[2] + d[2]))
        else:  # nudge
            if max(abs(d[0]), abs(d[1]), abs(d[2])) > self.rules.max_nudge_m:
                inner.let_go("jump")
                return "jump: a nudge too large; the hand let go"
            base = inner.hand.target if inner.hand.target is not None else inner.goal
            why = inner.set_target((base[0] + d[0], base[1] + d[1], base[2] + d[2]))
        if why is not None:
            self.anchor = None
            return f"the hand let go: {why}"
        return None
