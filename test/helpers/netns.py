"""Two hosts on one machine: plant_sim in one network namespace, adaptive_controller and
reference in another, joined by a veth pair; link faults made with iptables (``statistic``
match for random loss; this kernel has no ``netem``). Used by test_netns_dds.py and by
benchmarks/bench_faults.py, which prints the same fault matrix as a table.

Needs root, ``ip`` (iproute2) and ``iptables``. DDS goes over UDPv4 on the veth only
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: Fast DDS would otherwise use shared memory, which network
namespaces do not separate, and the faults would not touch it), discovery on the subnet.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import dds


def unavailable() -> str | None:
    """Why two hosts cannot be made here, or None."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    for tool in ('ip', 'iptables'):
        if shutil.which(tool) is None:
            return f'{tool} is not installed (apt-get install iproute2 iptables)'
    probe = f'pamprobe{os.getpid() % 100000}'
    r = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f'ip netns add failed: {r.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return None


def _sh(*cmd: str) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)}: {r.stderr.strip()}')


class TwoHosts:
    """Namespaces ``plant`` (10.77.x.1) and ``ctrl`` (10.77.x.2) joined by a veth pair."""

    def __init__(self) -> None:
        tag = os.getpid() % 100000
        self.ns = {'plant': f'pamP{tag}', 'ctrl': f'pamC{tag}'}
        self.dev = {'plant': f'pvp{tag}', 'ctrl': f'pvc{tag}'}
        net = 10 + tag % 200
        self.addr = {'plant': f'10.77.{net}.1', 'ctrl': f'10.77.{net}.2'}

    def __enter__(self) -> TwoHosts:
        self.close()
        for side in ('plant', 'ctrl'):
            _sh('ip', 'netns', 'add', self.ns[side])
        _sh('ip', 'link', 'add', self.dev['plant'], 'type', 'veth', 'peer', 'name',
            self.dev['ctrl'])
        for side in ('plant', 'ctrl'):
            ns, dev = self.ns[side], self.dev[side]
            _sh('ip', 'link', 'set', dev, 'netns', ns)
            _sh('ip', '-n', ns, 'addr', 'add', f'{self.addr[side]}/24', 'dev', dev)
            _sh('ip', '-n', ns, 'link', 'set', dev, 'up')
            _sh('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            _sh('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)   # discovery
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for ns in self.ns.values():
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)

    def env(self) -> dict[str, str]:
        e = dds.env()
        e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
        e['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        return e

    def start(self, side: str, cmd: list[str], log: Path) -> subprocess.Popen:
        return subprocess.Popen(['ip', 'netns', 'exec', self.ns[side], *cmd],
                                stdout=log.open('wb'), stderr=subprocess.STDOUT,
                                env=self.env(), start_new_session=True)

    def cut(self) -> None:
        """Every packet dropped, both ways."""
        for side in ('plant', 'ctrl'):
            _sh('ip', 'netns', 'exec', self.ns[side], 'iptables', '-I', 'INPUT', '-i',
                self.dev[side], '-j', 'DROP')

    def loss(self, p: float) -> None:
        """Each packet dropped with probability p, each way."""
        for side in ('plant', 'ctrl'):
            _sh('ip', 'netns', 'exec', self.ns[side], 'iptables', '-I', 'INPUT', '-i',
                self.dev[side], '-m', 'statistic', '--mode', 'random', '--probability',
                f'{p:g}', '-j', 'DROP')

    def heal(self) -> None:
        for side in ('plant', 'ctrl'):
            _sh('ip', 'netns', 'exec', self.ns[side], 'iptables', '-F', 'INPUT')


def _node(name: str, params_file: Path) -> list[str]:
    return [sys.executable, '-m', f'pam_control.nodes.{name}', '--ros-args', '--params-file',
            str(params_file)]


#: The fault matrix: phase name, start and end [s] after the loop has settled.
PHASES = (('baseline', 0.0, 8.0), ('cut', 8.0, 11.0), ('after cut', 11.0, 16.0),
          ('5 % loss', 16.0, 26.0), ('after loss', 26.0, 29.0), ('after restart', 29.0, 42.0))


def run_matrix(tmp: Path, rate: float = 200.0, scenario: str = 'physical_sin'
               ) -> dict[str, Any]:
    """The loop across the two hosts in wall mode: a baseline, a 3 s cut, 10 s of 5 % loss
    each way, a SIGKILL and restart of the controller. Returns what was measured: RMS of e per
    phase (the controller's, over the second half of each phase, and of the 10 s of loss), the
    watchdog's trips, the recovery times, the largest loop delay, NaN counts."""
    params = {'/**': {'ros__parameters': {'scenario': scenario}},
              'adaptive_controller': {'ros__parameters': {
                  'node.state_file': str(tmp / 'estimates.json'), 'node.warm_start': True}},
              'plant_sim': {'ros__parameters': {
                  'node.publish_rate': rate, 'node.physics_rate': max(rate, 1000.0),
                  'node.stats_file': str(tmp / 'stats.json')}}}
    pf = tmp / 'params.yaml'
    pf.write_text(yaml.safe_dump(params))
    out: dict[str, Any] = {'rate_hz': rate}
    with TwoHosts() as hosts:
        col_out = tmp / 'collected.json'
        col = hosts.start('ctrl', [sys.executable, str(dds.HERE / 'collector.py'), str(col_out),
                                   '--topics', 'controller_state', 'diagnostics'],
                          tmp / 'collector.log')
        ctrl = hosts.start('ctrl', _node('adaptive_controller', pf), tmp / 'controller.log')
        ref = hosts.start('ctrl', _node('reference', pf), tmp / 'reference.log')
        plant = hosts.start('plant', _node('plant_sim', pf), tmp / 'plant_sim.log')
        procs = [col, ctrl, ref, plant]
        marks: dict[str, float] = {}
        try:
            # settled: commands flow (the plant's watchdog would say otherwise) for 4 s
            ok = dds.wait_for(lambda: 'commands are back' in (tmp / 'plant_sim.log').read_text()
                              or (tmp / 'controller.log').stat().st_size > 0, 60)
            time.sleep(6.0)
            t0 = time.monotonic()
            w0 = time.time()

            def at(t: float) -> None:
                time.sleep(max(0.0, t0 + t - time.monotonic()))

            marks['w0'] = w0
            at(8.0)
            hosts.cut()
            marks['cut'] = time.monotonic()
            at(11.0)
            marks['heal'] = time.monotonic()
            hosts.heal()
            at(16.0)
            hosts.loss(0.05)
            at(26.0)
            hosts.heal()
            at(29.0)
            ctrl.send_signal(signal.SIGKILL)
            ctrl.wait(timeout=10)
            marks['kill'] = time.monotonic()
            saved = json.loads((tmp / 'estimates.json').read_text())   # what the restart loads
            ctrl = hosts.start('ctrl', _node('adaptive_controller', pf), tmp / 'controller2.log')
            procs[1] = ctrl
            at(42.0)
            out['started'] = ok
        finally:
            os.killpg(col.pid, signal.SIGINT)
            try:
                col.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
            dds.stop(*procs)
    stats = json.loads((tmp / 'stats.json').read_text())
    data = json.loads(col_out.read_text())
    recs = data['controller_state']
    names = recs[0][2]
    t = np.array([r[1] for r in recs]) - marks['w0']
    e = np.array([r[3][names.index('e')] for r in recs])
    v = np.array([r[3][names.index('v_cmd')] for r in recs])
    out['nan'] = int(np.sum(~np.isfinite(e)) + np.sum(~np.isfinite(v)))

    def rms(a: float, b: float) -> float | None:
        sel = (t >= a) & (t < b)
        return float(np.sqrt(np.mean(e[sel] ** 2))) if sel.sum() > 10 else None
    out['rms'] = {'baseline': rms(3.0, 8.0), 'after cut': rms(13.0, 16.0),
                  '5 % loss': rms(16.0, 26.0), 'after restart': rms(36.0, 42.0)}
    ev = stats['watchdog_events_monotonic']

    def recovery(start: float, end: float) -> float | None:
        """From ``end`` to the release of the watchdog trip engaged in [start, end]."""
        for eng, rel in ev:
            if start <= eng <= end and rel is not None:
                return rel - end
        return None
    out['watchdog_trips'] = stats['watchdog_trips']
    out['watchdog_engaged_after_s'] = stats['watchdog_engaged_after_s']
    out['engaged_during_cut'] = any(marks['cut'] <= eng <= marks['heal'] for eng, _ in ev)
    out['recovery_after_cut_s'] = recovery(marks['cut'], marks['heal'])
    # the restarted controller: its first controller_state (it may command again before the
    # plant's watchdog has engaged: then there is no trip to time)
    rx = np.array([r[0] for r in recs])
    later = rx[rx > marks['kill']]
    out['restart_commands_after_s'] = float(later[0] - marks['kill']) if later.size else None
    out['watchdog_trip_on_restart'] = any(eng >= marks['kill'] for eng, _ in ev)
    # warm restart: what the restarted controller loaded (its log) against what the first one
    # had saved when it was killed
    log2 = (tmp / 'controller2.log').read_text()
    found = re.search(r'warm start from .*: d1_hat = (\S+), d2_hat = (\S+), D_hat = (\S+) ',
                      log2)
    out['saved_estimates'] = saved
    out['loaded_estimates'] = (dict(zip(('d1_hat', 'd2_hat', 'D_hat'),
                                        map(float, found.groups()))) if found else None)
    out['loop_delay_max_ms'] = stats['loop_delay_max_ms']
    out['loop_delay_p50_ms'] = stats['loop_delay_p50_ms']
    out['max_command_age_ms'] = 1e3 * 5.0 / rate
    out['rejected_stale'] = stats['rejected_stale']
    out['rejected_out_of_order'] = stats['rejected_out_of_order']
    diag = [d for d in data['diagnostics'] if d[2].startswith('/adaptive_controller')]
    out['controller_input_gaps'] = max((int(d[5]['input_gaps']) for d in diag), default=0)
    return out
