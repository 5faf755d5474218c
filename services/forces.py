"""``cathlab forces``: reduce the contact forces of every physics step to the one stylus force.

Subscribes:
    ``physics/contacts`` (ContactForces) — every contact of step k, N on the catheter;
    ``physics/base_wrench`` (BaseWrench) — gripper-on-catheter wrench of step k (mode 4), only
    while the ContactForces do not carry it (see below);
    ``physics/catheter_state`` (CatheterState) — latest node positions, for the application point;
    ``gateway/force_command`` and ``viewer/force_command`` (ForceHandlingCommand) — mode/grouping.
Publishes:
    ``forces/haptic_force`` (HapticForce) — one per ContactForces, with its ``step`` and
    ``sim_time``; ``forces/status`` (ServiceStatus) with ``info``: steps, held_for_wrench,
    missing_wrench, ignored_commands, bad_contacts, mode, grouping, haptic_force_N (|latest
    rendered force|), max_haptic_force_N, stale_steps, wrench_subscribed (1 while the BaseWrench
    subscription is held).

Clocks: in lockstep every ContactForces is answered as it arrives. In realtime the service
sleeps until a ContactForces arrives (`Service.event_loop`), then takes the waiting wrenches and
renders only the newest waiting ContactForces: when the machine is too busy for this service to keep up, older steps are skipped
(counted in ``stale_steps``) instead of queueing up (on a loaded 2-core machine that queue had
held the rendered force 100+ ms behind the physics). ContactForces that
    `handle_forces` rejects (a node index out of range, NaN) are rendered as no force.

What is rendered (world frame W, N): `sim_core.handle_forces` with the scene's ``[forces]``
settings, reduced to one force — none → zero force, node NaN, applied at the tip; one → that
force at its node; several (mode 0) or a sum (mode 3) → their resultant, node NaN, applied at the
tip. Mode 4 renders ``-BaseWrench.force_W`` at node 0 (the reaction the hand on the gripper
feels). A mode or grouping change moves the rendered force and point linearly, over
``blend_time_s`` of sim time, from the values published just before the change to the new mode's
live output (``blending=True`` meanwhile).

The base wrench of a step: cathlab's physics sends it inside ContactForces (``base_force_W``,
schema 3). The service subscribes to ``physics/base_wrench`` at start and drops that subscription
at the first ContactForces that carries it (the physics then delivers its BaseWrench to nobody:
one delivery per step less, ~0.1 ms of CPU); a ContactForces without it (another producer) brings
the subscription back. From BaseWrench, contacts and base wrench of a step are paired by ``step``
whatever their arrival order: physics publishes the wrench first; if contacts come first while
mode 4 is on, they are held until the wrench of their step arrives (or, if it never does, until
the next step's contacts, when the latest wrench is used and ``missing_wrench`` counted).
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time

import numpy as np

from protocol import (
    BaseWrench,
    CatheterState,
    ContactForces,
    ForceHandlingCommand,
    HapticForce,
    to_array,
)
from services._forces_render import (
    WRENCH_HISTORY,
    ForcesConfigError,
    ForcesParams,
    HapticRenderer,
    Rendered,
    StepPairer,
    point_at_node,
)
from services.runtime import LatencyWindow, Service, Subscriber, add_runtime_args
from sim_core.forces import GROUPING_MODELS, MODES, warm_kernel

__all__ = ["WRENCH_HISTORY", "ForcesConfigError", "ForcesParams", "ForcesService", "HapticRenderer",
           "Rendered", "StepPairer", "build_parser", "main", "point_at_node"]

_NO_NODE = np.zeros(0, dtype=np.int32)
_NO_FORCE = np.zeros((0, 3))


class ForcesService(Service):
    """The forces process (see the module docstring for keys, types and behaviour).

    Subscribes ``physics/contacts`` (ContactForces), ``physics/base_wrench`` (BaseWrench),
    ``physics/catheter_state`` (CatheterState), ``gateway/force_command`` and
    ``viewer/force_command`` (ForceHandlingCommand); publishes ``forces/haptic_force`` (HapticForce).
    """

    name = "forces"

    def __init__(self, args: argparse.Namespace | None = None) -> None:
        super().__init__(args)
        self.params: ForcesParams | None = None  # `main` sets it before run() to fail early

    def load_params(self) -> ForcesParams:
        """The scene's ``[forces]`` with the CLI overrides. Raises ForcesConfigError, ConfigError."""
        if self.params is None:
            self.params = ForcesParams.from_config(self.scene.forces, self.args)
        return self.params

    def setup(self) -> None:
        params = self.load_params()
        if params.verbose:  # handle_forces logs on sim_core.forces: route it to our handlers
            lib_log = logging.getLogger("sim_core.forces")
            lib_log.setLevel(logging.INFO)
            lib_log.handlers[:] = logging.getLogger("cathlab").handlers
        self.renderer = HapticRenderer(params)
        self._warm_kernel()
        self.pairer = StepPairer()
        self._lock = threading.Lock()
        self._steps = 0
        self._ignored = 0
        self._bad_steps = 0
        self._force_N = self._max_force_N = 0.0  # |rendered force|: latest, largest (for the status)
        self.pub = self.publisher("haptic_force", HapticForce, qos="realtime")
        polled = self.clock == "realtime"  # realtime: the newest step wins (module docstring)
        self._inbox: list[ContactForces] = []
        self._stale = 0
        self._contacts_age = LatencyWindow()
        self._wrench_sub: Subscriber[BaseWrench] | None = None
        self._wrench_wanted = True  # False once the ContactForces carry the base wrench
        self._sync_wrench_subscription()
        self._contacts_sub = self.subscribe("physics", "contacts", ContactForces,
                                            self._inbox.append if polled else self._on_contacts,
                                            qos="realtime", polled=polled)
        self.subscribe("physics", "catheter_state", CatheterState, self._on_state, qos="data")
        for source in ("gateway", "viewer"):
            self.subscribe(source, "force_command", ForceHandlingCommand, self._on_command)
        self.log.info("mode %d, grouping %d, threshold %g N, clusterization factor %d, blend %g s",
                      params.mode, params.grouping_model, params.threshold, params.clusterization_factor,
                      params.blend_time_s)

    def _warm_kernel(self) -> None:
        """`handle_forces`' kernel loaded before the service is alive: else the first step with
        contacts waited for it."""
        t0 = time.perf_counter()
        warm_kernel()
        self.log.info("force handling kernel ready in %.2f s", time.perf_counter() - t0)

    # -- inputs (Zenoh threads) ------------------------------------------------------------
    def _on_wrench(self, msg: BaseWrench) -> None:
        with self._lock:
            for contacts, base in self.pairer.add_wrench(msg.step, msg.force_W.numpy()):
                self._publish(contacts, base)

    def _on_contacts(self, msg: ContactForces) -> None:
        with self._lock:
            ready = []
            self._wrench_wanted = msg.base_force_W is None
            if msg.base_force_W is not None:  # its own step's wrench: stored first, so it pairs at once
                ready = self.pairer.add_wrench(msg.step, msg.base_force_W.numpy())
            for contacts, base in ready + self.pairer.add_contacts(msg, self.renderer.needs_base):
                self._publish(contacts, base)

    def _sync_wrench_subscription(self) -> None:
        """Hold the BaseWrench subscription exactly while it is wanted (in the service's own
        thread: never undeclared from inside a Zenoh callback)."""
        if self._wrench_wanted and self._wrench_sub is None:
            # a callback, not polled: the service wakes for ContactForces only, and a step held for its
            # wrench is released as soon as the wrench arrives
            self._wrench_sub = self.subscribe("physics", "base_wrench", BaseWrench, self._on_wrench,
                                              qos="realtime")
        elif not self._wrench_wanted and self._wrench_sub is not None:
            self._wrench_sub.close()
            self._wrench_sub = None
            self.log.info("the contacts carry the base wrench: BaseWrench subscription dropped")

    def loop(self) -> None:
        if self.clock == "lockstep":
            while not self.stop_event.wait(0.05):
                self._sync_wrench_subscription()
        else:  # woken by each ContactForces (no polling period: no wake-up finds nothing to do)
            self.event_loop(self._contacts_sub, self._poll)

    def _poll(self) -> None:
        """Realtime: the waiting wrenches (in order: they pair and may release a held step), then
        only the newest waiting ContactForces."""
        self.poll_inputs()  # in subscription order: the wrenches first
        if self._inbox:
            newest = self._inbox[-1]
            self._stale += len(self._inbox) - 1
            self._inbox.clear()
            self._on_contacts(newest)
            self._sync_wrench_subscription()

    def _on_state(self, msg: CatheterState) -> None:
        with self._lock:
            self.renderer.set_catheter(msg.p_W.numpy())

    def _on_command(self, msg: ForceHandlingCommand) -> None:
        with self._lock:
            try:
                changed = self.renderer.command(msg.mode, msg.grouping, msg.cycle_mode, msg.toggle_grouping)
            except ValueError as exc:
                self._ignored += 1
                self.log.warning("ignored command: %s", exc)
                return
            if changed:
                self.log.info("mode %d, grouping %d (blending over %g s)", self.renderer.mode,
                              self.renderer.grouping, self.renderer.params.blend_time_s)

    # -- output (under the lock) -------------------------------------------------------------
    def _publish(self, msg: ContactForces, base_W: np.ndarray | None) -> None:
        self._contacts_age.add_age(msg.trace_ns)  # how old the device sample behind this step is now
        try:
            out = self.renderer.render(msg.sim_time, msg.node.numpy(), msg.force_W.numpy(), msg.n_nodes, base_W)
        except ValueError as exc:  # bad contacts (node out of range, NaN): render no force, never die
            self._bad_steps += 1
            if self._bad_steps in (1, 10, 100) or self._bad_steps % 1000 == 0:
                self.log.warning("step %d rendered as no force (%d so far): %s", msg.step, self._bad_steps, exc)
            out = self.renderer.render(msg.sim_time, _NO_NODE, _NO_FORCE, max(msg.n_nodes, 1), None)
        self._steps += 1
        self._force_N = math.hypot(*out.force_W.tolist())
        self._max_force_N = max(self._max_force_N, self._force_N)
        self.pub.put(HapticForce(
            step=msg.step, sim_time=msg.sim_time, trace_ns=msg.trace_ns, force_W=to_array(out.force_W), node=out.node,
            p_W=to_array(out.p_W), mode=out.mode, grouping=out.grouping, blending=out.blending))

    def status_info(self) -> dict[str, float]:
        if not hasattr(self, "renderer"):  # the "starting" status comes before setup()
            return {}
        with self._lock:
            return {
                "steps": float(self._steps),
                "held_for_wrench": float(self.pairer.held_count),
                "missing_wrench": float(self.pairer.missing),
                "ignored_commands": float(self._ignored),
                "bad_contacts": float(self._bad_steps),
                "mode": float(self.renderer.mode),
                "grouping": float(self.renderer.grouping),
                "haptic_force_N": self._force_N,
                "max_haptic_force_N": self._max_force_N,
                "stale_steps": float(self._stale),
                "wrench_subscribed": float(self._wrench_sub is not None),
                **self._contacts_age.summary("input_age", "ms"),
            }


def build_parser() -> argparse.ArgumentParser:
    """The ``cathlab forces`` argument parser (runtime arguments + force-handling overrides)."""
    parser = argparse.ArgumentParser(
        prog="cathlab forces",
        description="Force handling: reduce each physics step's contact forces to one HapticForce "
                    "(settings from the scene's [forces] section; the options below override them).")
    add_runtime_args(parser)
    parser.add_argument("--mode", type=int, choices=sorted(MODES),
                        help="0 all (resultant), 1 tip cluster, 2 strongest, 3 sum, 4 base force")
    parser.add_argument("--grouping", type=int, choices=sorted(GROUPING_MODELS),
                        help="0 Gaussian at the centre of gravity, 1 at the node of highest |f|")
    parser.add_argument("--threshold", type=float, metavar="N",
                        help="force threshold per node, N (>= 0)")
    parser.add_argument("--clusterization-factor", type=int, metavar="K",
                        help="longest run of force-free nodes inside one cluster (>= 0)")
    parser.add_argument("--verbose", action="store_true", help="log every approximated force")
    return parser


def main(argv: list[str]) -> int:
    """``cathlab forces``: run the service until SIGINT/SIGTERM; 2 on a configuration error."""
    args = build_parser().parse_args(argv)
    from sim_core.scene import ConfigError

    service = ForcesService(args)
    try:
        service.load_params()
    except (ForcesConfigError, ConfigError) as exc:
        print(f"cathlab forces: {exc}", file=sys.stderr)
        return 2
    return service.run()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
