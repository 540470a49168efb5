"""What the reference node publishes, without ROS: windows of y_r samples, when each is due,
and when the limits' report is due.

A window is ``points`` samples ``point_period`` apart from its time t, each clamped to the
joint's limits (core.control.limits: the first sample counts the excursions). Sim time (lockstep):
a window at each /clock whose time reaches the next one (``1 / rate`` later, within the 1 us of
a stamp's rounding), and again when the same /clock comes twice (the plant waits for that step:
the window went astray); its samples on the grid, ``(k0 + i) * point_period``, the very floats
the offline simulator uses. Wall time: t counts from the loop's first command (or the node's
start), y_r(0) until then.
"""

from __future__ import annotations

from pam_control.core.base import NS_PER_S, SAME_STEP_NS, split_ns
from pam_control.core.config.settings import ReferenceNodeSettings
from pam_control.core.control.limits import ReferenceLimiter
from pam_control.core.plant.reference import ReferenceFn, Triple


class ReferenceWindows:
    """The reference node's rules: windows, their timing, the report's."""

    def __init__(self, ref: ReferenceFn, settings: ReferenceNodeSettings) -> None:
        self.ref = ref
        self.settings = settings
        #: y_r within the joint's limits: clamped, said once per excursion
        self.limiter = ReferenceLimiter(settings.position_limits, settings.velocity_limit)
        #: each sample's offset from the window's stamp, (sec, nanosec)
        self.offsets = [split_ns(int(round(i * settings.point_period * 1e9)))
                        for i in range(settings.points)]
        self._period_ns = int(round(1e9 / settings.rate))
        self._next_ns: int | None = None
        self._last_clock_ns: int | None = None
        self._next_report_ns = NS_PER_S
        self._clamped_reported = 0
        self.t0_ns: int | None = None           # wall time: t = 0 (None: y_r(0) until then)

    def set_settings(self, settings: ReferenceNodeSettings) -> None:
        """Settings changed at run time (the limits: the rest is read-only)."""
        self.settings = settings
        self.limiter.set(settings.position_limits, settings.velocity_limit)

    def short_window(self) -> str:
        """A warning when a window does not reach the next message ('' when it does)."""
        st = self.settings
        if st.points * st.point_period < 1.0 / st.rate:
            return (f'a window of {st.points} x {st.point_period} s does not cover the '
                    f'{1.0 / st.rate:.4g} s between messages: the controller will extrapolate '
                    'or wait')
        return ''

    def samples(self, t: float, on_grid: bool = False) -> tuple[list[Triple], str]:
        """The window at t: its samples, and why its first one began an excursion beyond the
        limits ('' when it did not).

        ``on_grid`` (sim time): t is a multiple k0 of point_period, and sample i is evaluated
        at (k0 + i) * point_period, the very float the offline simulator uses for step k0 + i
        (t + i * h can differ from it in the last bit, and the psi_sgn term of (26), of slope
        1/delta0^4 at 0, amplifies that into a different run).
        """
        ref, h = self.ref, self.settings.point_period
        k0 = round(t / h) if on_grid else 0
        if on_grid and abs(k0 * h - t) > 1e-9:
            on_grid = False
        out: list[Triple] = []
        lim = self.limiter
        limited = lim.active
        why = ''
        for i in range(len(self.offsets)):
            y = ref((k0 + i) * h if on_grid else t + i * h)
            if limited:
                y = lim.apply(*y, count=i == 0)     # the first sample counts excursions
                if i == 0 and lim.new_excursion:
                    why = lim.last_why
            out.append(y)
        return out, why

    def on_clock(self, ns: int) -> tuple[bool, bool]:
        """A /clock at ns [ns]: (the limits' report is due, a window is due)."""
        report = ns >= self._next_report_ns
        if report:
            self._next_report_ns = (ns // NS_PER_S + 1) * NS_PER_S
        window = self._next_ns is None or ns >= self._next_ns - SAME_STEP_NS
        if window:
            self._next_ns = ns + self._period_ns
        elif ns == self._last_clock_ns:
            window = True                       # the same /clock again: the window went astray
        self._last_clock_ns = ns
        return report, window

    def wall_t(self, now_ns: int) -> float:
        """Wall time: t of y_r at now_ns [s] (0 until t0 is known, and never before it)."""
        return 0.0 if self.t0_ns is None else max(0.0, (now_ns - self.t0_ns) * 1e-9)

    def report(self) -> tuple[bool, str, list[tuple[str, object]]]:
        """The limits' report: (warn, message, values); the window counts from the last one."""
        lim = self.limiter
        clamped = lim.clamped - self._clamped_reported
        self._clamped_reported = lim.clamped
        st = self.settings
        return (bool(clamped),
                (f'y_r beyond the joint limits: {clamped} samples clamped in the last second'
                 if clamped else 'y_r within the joint limits'),
                [('position_limits', list(st.position_limits)),
                 ('velocity_limit', st.velocity_limit),
                 ('reference_clamped_samples', lim.clamped),
                 ('reference_clamped_window', clamped),
                 ('reference_excursions', lim.excursions)])
