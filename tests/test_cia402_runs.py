"""CiA 402 family, whole runs: the demo path tracks with lockstep over a virtual bus equal to the
direct run (seeded frame loss too); heartbeat loss, an EMCY and the statusword's fault bit each
end in a safe stop (quick stop, zero torque, disable) within the stated bound; `check` probes
without enabling; a recorded run decodes with the family's DBC; python canopen, as an
independent master, drives the emulated drives to OPERATION ENABLED and sees CST feedback."""

from __future__ import annotations

import uuid
from dataclasses import replace

import pytest
from served_arm import canopen_master, check_in_process, served

from firmware_sim.cia402.arm import Cia402Arm
from firmware_sim.faults import Fault
from firmware_sim.simulator import SIMULATOR
from mus_hil.drives.cia402 import objects as o
from mus_hil.protocol import NmtState
from mus_hil.rig import default_rig_path, load_rig
from mus_hil.runs import RunOptions, run_simulated

RIG = default_rig_path().parent / "cia402-2dof.toml"
FAULT_CYCLE = 300            # SYNCs into the run (start-up included) when a fault is injected


@pytest.fixture(scope="module")
def rig():
    base = load_rig(RIG)
    return replace(base, trajectory=replace(base.trajectory, approach_s=0.3))


class FaultingArm(Cia402Arm):
    """The emulated drives, with `inject(arm)` run once when SYNC number FAULT_CYCLE arrives; it
    notes the controlwords that reach drive 2 after that and the SYNCs answered after it."""

    def __init__(self, rig, inject, **kwargs):
        super().__init__(rig, **kwargs)
        self.inject = inject
        self.injected_at: int | None = None
        self.stop_seen_at: int | None = None
        self.controlwords: list[int] = []

    def handle(self, frame, now):
        extra = []
        if frame.arbitration_id == 0x080 and self.injected_at is None and self.cycles + 1 == FAULT_CYCLE:
            extra = self.inject(self) or []          # an EMCY it raises goes out before the SYNC's TPDOs
            self.injected_at = self.cycles + 1
        if self.injected_at is not None and frame.arbitration_id == 0x202:
            word = int.from_bytes(frame.data[:2], "little")
            self.controlwords.append(word)
            if word == o.CW_QUICK_STOP and self.stop_seen_at is None:
                self.stop_seen_at = self.cycles
        return extra + super().handle(frame, now)


class Simulated:
    def __init__(self, make):
        self.make = make
        self.arms = []

    def arm(self, rig, protocol, mode, overrides=None):
        arm = self.make(rig, mode)
        self.arms.append(arm)
        return arm

    def serve(self, port, arm):
        return SIMULATOR.serve(port, arm)

    def expect_many_runs(self):
        SIMULATOR.expect_many_runs()

    def program(self):
        return SIMULATOR.program()


def run(rig, mode="direct", controller="pd", duration=0.3, simulator=None, bus=None):
    options = RunOptions(controller=controller, mode=mode, duration=duration,
                         bus=bus or (f"virtual:c402-{uuid.uuid4().hex[:8]}" if mode != "direct" else None))
    return run_simulated(rig, None, options, simulator=simulator or SIMULATOR)


def test_lockstep_over_a_virtual_bus_equals_direct_and_tracks(rig):
    direct, bus = run(rig), run(rig, mode="lockstep")
    assert direct.completed and bus.completed, (direct.reason, bus.reason)
    assert bus.digest == direct.digest != ""
    assert max(direct.metrics.rms_error()) < 5e-3
    assert "ignored" not in direct.counters                 # TPDO1 is a part of the sample, not noise


def test_seeded_frame_loss_lockstep_equals_direct(rig):
    faults = "drop=0.01&seed=3"
    direct = run(rig, bus=f"virtual:x?{faults}")
    bus = run(rig, mode="lockstep", bus=f"virtual:c402-{uuid.uuid4().hex[:8]}?{faults}")
    assert direct.digest == bus.digest != ""
    assert direct.counters["injected_tx_dropped"] + direct.counters["injected_rx_dropped"] > 0
    assert direct.counters["unpaired_pdo"] > 0            # a lost TPDO1 leaves its TPDO2 alone: no sample


@pytest.mark.parametrize("controller", ["acd", "nzs", "nzs-et", "oracle"])
def test_every_controller_tracks_on_the_cia402_rig(rig, controller):
    result = run(rig, controller=controller, duration=1.0)
    assert result.completed, result.reason
    assert max(result.metrics.rms_error()) < 5e-3


def _stopped_safely(arm):
    drive = arm.drives[1]
    assert arm.stop_seen_at is not None, arm.controlwords
    assert o.CW_QUICK_STOP in arm.controlwords and arm.controlwords[-1] == o.CW_DISABLE_VOLTAGE
    assert all(d.applied_torque() == 0.0 for d in arm.drives)
    assert drive.state is o.DriveState.SWITCH_ON_DISABLED or drive.state is o.DriveState.FAULT
    assert all(d.nmt == NmtState.PRE_OPERATIONAL for d in arm.drives)


def test_an_emcy_stops_the_run_in_the_cycle_it_arrives(rig):
    sim = Simulated(lambda rig, mode: FaultingArm(rig, lambda a: a.drives[1].raise_fault(Fault.VELOCITY_LIMIT),
                                                  mode=mode))
    result = run(rig, duration=2.0, simulator=sim)
    arm = sim.arms[0]
    assert not result.completed and result.exit_code == 3
    assert result.reason == "node 2 EMCY 0x8400 (error register 0x01, manufacturer 0000000000)"
    assert arm.stop_seen_at - arm.injected_at == 0          # bound: no further cycle is commanded


def test_the_statusword_fault_bit_alone_stops_the_run_within_two_cycles(rig):
    def fault_without_emcy(arm):
        drive = arm.drives[1]
        drive.od.store(0x1014, 0, 0x8000_0082)             # EMCY not valid (CiA 301): only the statusword tells
        return drive.raise_fault(Fault.POSITION_LIMIT)

    sim = Simulated(lambda rig, mode: FaultingArm(rig, fault_without_emcy, mode=mode))
    result = run(rig, duration=2.0, simulator=sim)
    arm = sim.arms[0]
    assert not result.completed and result.exit_code == 3
    assert result.reason == "node(s) 2 report a fault in their JointState status"
    assert arm.drives[1].emcy_log == []
    assert arm.stop_seen_at - arm.injected_at <= 1          # bound: the fault bit in two samples in a row
    _stopped_safely(arm)


def test_heartbeat_loss_stops_the_run_within_the_heartbeat_timeout(rig):
    sim = Simulated(lambda rig, mode: FaultingArm(rig, lambda a: a.drives[1].od.store(0x1017, 0, 0), mode=mode))
    result = run(rig, duration=2.0, simulator=sim)
    arm = sim.arms[0]
    limit = round(rig.safety.heartbeat_timeout / rig.cycle_period)
    assert not result.completed and result.exit_code == 3
    assert result.reason == "node 2 heartbeat lost: none for more than 0.35 s"
    heartbeat_cycles = round(rig.firmware.heartbeat_period / rig.cycle_period)
    # bound: the heartbeat timeout after the last heartbeat (which came at most one period before),
    # confirmed by the next sample
    assert limit - heartbeat_cycles <= arm.stop_seen_at - arm.injected_at <= limit + 2
    _stopped_safely(arm)


def test_a_drive_that_drops_out_of_operation_enabled_is_a_safe_stop(rig):
    sim = Simulated(lambda rig, mode: FaultingArm(
        rig, lambda a: setattr(a.drives[0], "state", o.DriveState.SWITCH_ON_DISABLED), mode=mode))
    result = run(rig, duration=2.0, simulator=sim)
    assert not result.completed
    assert result.reason.startswith("node 1 is not in OPERATION ENABLED (statusword 0x0250")


def test_check_reads_the_drives_over_sdo_and_never_enables_them(rig):
    arm = Cia402Arm(rig)
    result, sent = check_in_process(rig, arm)
    assert result.problems == [] and result.sampled, result.problems
    assert {f.arbitration_id for f in sent} == {0x601, 0x602} and all(f.data[0] == 0x40 for f in sent)
    assert all(d.nmt == NmtState.PRE_OPERATIONAL and d.state is o.DriveState.SWITCH_ON_DISABLED for d in arm.drives)
    line = result.observation.node_lines(True)[0]
    assert line.startswith("node 1 (shoulder): heartbeat PRE-OPERATIONAL") and "encoder -0.30000 rad" in line
    assert "statusword 0x0250 (SWITCH ON DISABLED)" in line and "rated torque 250 mN·m" in line


def test_check_names_a_drive_in_fault(rig):
    arm = Cia402Arm(rig)
    arm.drives[1].raise_fault(Fault.COMMAND_WATCHDOG)
    result, _ = check_in_process(rig, arm)
    assert any(p.startswith("drive 2 is in FAULT (error register 0x11)") for p in result.problems), result.problems


def test_python_canopen_as_an_independent_master_drives_the_emulated_drives(rig):
    """Identity over SDO, the shipped EDS, the PDO mapping read back, NMT, the 402 state machine to
    OPERATION ENABLED, and cyclic synchronous torque feedback on counter-less SYNC."""
    from mus_hil.drives.cia402.configure import default_eds_path

    arm = Cia402Arm(rig, mode="realtime")
    with served(arm, "c402master") as channel, canopen_master(channel) as network:
        node = network.add_node(1, str(default_eds_path()))
        node.sdo.RESPONSE_TIMEOUT = 2.0
        assert node.sdo[0x1000].raw == o.DEVICE_TYPE_SERVO
        assert node.sdo[0x1018][2].raw == 0x4D02
        assert node.sdo["Manufacturer device name"].raw == "mus_hil simulated CiA 402 servo drive"   # segmented
        node.tpdo.read()
        assert [v.index for v in node.tpdo[1].map] == [0x6041, 0x6077, 0x6064]
        assert node.tpdo[1].trans_type == 1
        node.nmt.state = "OPERATIONAL"
        node.nmt.wait_for_heartbeat(2.0)
        assert node.nmt.state == "OPERATIONAL"
        node.sdo["Modes of operation"].raw = 10
        for word, state in ((0x06, o.DriveState.READY_TO_SWITCH_ON), (0x07, o.DriveState.SWITCHED_ON),
                            (0x0F, o.DriveState.OPERATION_ENABLED)):
            node.sdo["Controlword"].raw = word
            assert o.drive_state(node.sdo["Statusword"].raw) is state
        network.sync.start(0.01)                                    # python canopen: SYNC without a counter
        try:
            node.tpdo[1].wait_for_reception(2.0)
            node.tpdo[1].wait_for_reception(2.0)
        finally:
            network.sync.stop()
        assert node.tpdo[1]["Statusword"].raw & 0x6F == 0x27        # OPERATION ENABLED, in the PDO
        position = node.tpdo[1]["Position actual value"].raw * 2 * 3.141592653589793 / 524288
        assert abs(position - rig.initial_position[0]) < 0.01
        assert node.sdo["Modes of operation display"].raw == o.CYCLIC_SYNCHRONOUS_TORQUE


def test_a_recorded_cia402_run_carries_the_familys_dbc_and_decodes_with_it(rig, tmp_path):
    from mus_hil.recording.format.log_reader import RunLog
    from mus_hil.recording.live.run_recording import RunRecording
    from mus_hil.recording.tools.report import build_report

    path = tmp_path / "c402.mcap"
    with RunRecording.start(path, rig, None, recorded_by="demo", controller="pd", mode="direct", duration=0.3,
                            bus=None) as recording:
        result = run_simulated(rig, None, RunOptions(controller="pd", mode="direct", duration=0.3),
                               simulator=SIMULATOR, observer=recording.observer, tap=recording.tap)
        recording.finish(result)
    log = RunLog(path)
    assert log.run.dbc_attachment == "cia402.dbc"
    topics = log.topics()
    for name in ("TPDO1_1", "TPDO2_2", "RPDO1_1", "SDO_rx_1", "SDO_tx_2", "node1/Heartbeat", "SYNC", "NMT"):
        assert any(name in t for t in topics), (name, topics)
    report = build_report(log)
    assert report.frames is not None and report.result.completed
    assert report.result.metrics.rms_error() == result.metrics.rms_error()
