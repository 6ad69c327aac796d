"""The real autopilots, run as SITL child processes: ArduCopter and PX4 (with its SIH quadrotor).

They are test tools the project does not ship: their builds are found through the environment,
``CCRRT_ARDUPILOT_SITL`` (the ``arducopter`` binary; ``copter.parm`` beside it is loaded as
defaults) and ``CCRRT_PX4_SITL`` (the PX4 folder with ``bin/px4`` and ``etc/``). Each run gets a
folder of its own (parameters wiped), listens on loopback only as far as the autopilot allows,
and is stopped with its own signal (ArduPilot SIGTERM, PX4 SIGINT), killed if it lingers.

Links (measured: ``../shared/*/README.md``):

* ArduCopter: SERIAL0 TCP 5760 + 10 N for the companion, SERIAL2 TCP 5763 + 10 N for a test
  harness (traffic injection, truth), N the SITL instance (``-I N``), picked free. Messages are
  routed between the two: an ADSB_VEHICLE sent into SERIAL2 reaches the companion unchanged.
  ``--speedup`` K runs it K times faster than real time, lock-step with its physics.
* PX4: UDP to 127.0.0.1:14540 (the onboard link, the companion listens there) and 14550 (the
  ground-station link, the harness listens there); one instance at a time.
  ``PX4_SIM_SPEED_FACTOR`` speeds up the SIH simulation.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

ARDUPILOT_ENV = "CCRRT_ARDUPILOT_SITL"
PX4_ENV = "CCRRT_PX4_SITL"
DEFAULT_HOME = (-35.363261, 149.165230, 584.0)


HOW_TO = 'README.md, "The real autopilots", says where to get it'


class AutopilotUnavailable(RuntimeError):
    """The environment does not say where the autopilot's build is (or it is not there); the
    message is one line naming the variable to set and where the README explains it."""


def ardupilot_binary() -> Path:
    """The ArduCopter SITL binary named by ``CCRRT_ARDUPILOT_SITL``."""
    path = os.environ.get(ARDUPILOT_ENV)
    if not path:
        raise AutopilotUnavailable(
            f"{ARDUPILOT_ENV} is not set: set it to an ArduCopter SITL build's arducopter "
            f"binary ({HOW_TO})"
        )
    if not Path(path).is_file():
        raise AutopilotUnavailable(f"{ARDUPILOT_ENV}={path} is not a file ({HOW_TO})")
    return Path(path)


def px4_folder() -> Path:
    """The PX4 SITL folder named by ``CCRRT_PX4_SITL`` (``bin/px4``, ``etc/``)."""
    path = os.environ.get(PX4_ENV)
    if not path:
        raise AutopilotUnavailable(
            f"{PX4_ENV} is not set: set it to a PX4 SITL build's folder (with bin/px4 and "
            f"etc/) ({HOW_TO})"
        )
    if not (Path(path) / "bin" / "px4").is_file():
        raise AutopilotUnavailable(f"{PX4_ENV}={path} has no bin/px4 ({HOW_TO})")
    return Path(path)


def autopilot_build(flavor: str) -> Path:
    """``ardupilot_binary()`` or ``px4_folder()`` by flavor name (AutopilotUnavailable)."""
    return ardupilot_binary() if flavor == "ardupilot" else px4_folder()


def _port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _listening(port: int) -> bool:
    """Some socket listens on TCP ``port`` (Linux /proc/net/tcp). Asked without binding the
    port: a probe that binds it can take it from the autopilot while it starts (seen in CI:
    ArduCopter's "bind failed on port 5760 - Address already in use")."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] == "0A" and int(fields[1].rsplit(":", 1)[1], 16) == port:
                return True
    return False


@dataclass
class Sitl:
    """A running autopilot: its process, and the connection strings of its two links."""

    flavor: str
    proc: subprocess.Popen
    workdir: Path
    companion_url: str  # pymavlink connection string for the companion
    harness_url: str  # ... for the test harness (traffic injection, truth)
    stop_signal: int
    log_path: Path

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.proc.poll() is not None:
            return
        self.proc.send_signal(self.stop_signal)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def __enter__(self) -> Sitl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_ardupilot(
    workdir: Path,
    speedup: float = 5.0,
    home: tuple[float, float, float] = DEFAULT_HOME,
    params: dict[str, float] | None = None,
    ready_timeout_s: float = 30.0,
    instance: int | None = None,
) -> Sitl:
    """ArduCopter SITL in ``workdir`` (quad "+", parameters wiped, ``params`` added to the
    defaults), its SERIAL0 and SERIAL2 listening on TCP. ``instance`` (``-I N``, ports
    5760 + 10 N ...): the first free one unless given, the next when another process took its
    ports between the look and ArduCopter's bind (programs that start several at once give
    each its own)."""
    binary = ardupilot_binary()
    workdir.mkdir(parents=True, exist_ok=True)
    if instance is not None:
        return _start_ardupilot(binary, workdir, speedup, home, params, ready_timeout_s, instance)
    free = [n for n in range(10) if all(_port_free(5760 + 10 * n + k) for k in (0, 2, 3))]
    for n in free:
        try:
            return _start_ardupilot(binary, workdir, speedup, home, params, ready_timeout_s, n)
        except _PortTaken:
            continue  # another process took that instance's ports after the look: the next
    raise RuntimeError("no free ArduPilot SITL instance (TCP ports 5760-5853 busy)")


class _PortTaken(RuntimeError):
    """ArduCopter could not bind its instance's ports (taken since they were seen free)."""


def _start_ardupilot(
    binary: Path,
    workdir: Path,
    speedup: float,
    home: tuple[float, float, float],
    params: dict[str, float] | None,
    ready_timeout_s: float,
    instance: int,
) -> Sitl:
    defaults = [str(binary.parent / "copter.parm")]
    if params:
        extra = workdir / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
        defaults.append(str(extra))
    lat, lon, alt = home
    log_path = workdir / "arducopter.log"
    cmd = [
        str(binary), "--model", "+", "--speedup", f"{speedup:g}",
        "--home", f"{lat},{lon},{alt},0", "--defaults", ",".join(defaults),
        "-I", str(instance), "-w", "--serial0", "tcp:0",
    ]  # fmt: skip
    with log_path.open("w") as log:
        proc = subprocess.Popen(cmd, cwd=workdir, stdout=log, stderr=subprocess.STDOUT)
    base = 5760 + 10 * instance
    sitl = Sitl(
        "ardupilot", proc, workdir, f"tcp:127.0.0.1:{base}", f"tcp:127.0.0.1:{base + 3}",
        signal.SIGTERM, log_path,
    )  # fmt: skip
    # Ready when this process says it bound both ports (another instance listening on them
    # would pass a connect test: two that picked the same free instance met that way).
    bound = (f"SERIAL0 on TCP port {base}", f"SERIAL2 on TCP port {base + 3}")
    deadline = time.monotonic() + ready_timeout_s
    while True:
        text = sitl.log_text()
        if "bind failed" in text or "listen failed" in text:  # both seen in CI
            sitl.stop()
            raise _PortTaken(f"instance {instance}: {text[-300:]}")
        if all(b in text for b in bound) and _listening(base) and _listening(base + 3):
            return sitl
        if proc.poll() is not None or time.monotonic() > deadline:
            sitl.stop()
            raise RuntimeError(f"ArduCopter SITL did not start: {text[-2000:]}")
        time.sleep(0.1)


def _px4_bin(px4: Path, workdir: Path) -> Path:
    """A bin folder whose px4-* commands are links to the px4 binary (the shared copy holds
    them as 3-byte text files, which the startup scripts cannot run)."""
    bin_dir = workdir / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    for f in (px4 / "bin").iterdir():
        link = bin_dir / f.name
        if link.is_symlink() or link.exists():
            continue
        if f.name == "px4":
            link.symlink_to(f.resolve())
        elif f.name.startswith("px4-") and f.suffix == ".sh":
            shutil.copy(f, link)
        elif f.name.startswith("px4-"):
            link.symlink_to("px4")
    return bin_dir / "px4"


def start_px4(
    workdir: Path,
    speed_factor: float = 5.0,
    home: tuple[float, float, float] = DEFAULT_HOME,
    ready_timeout_s: float = 30.0,
) -> Sitl:
    """PX4 SITL with the SIH quadrotor (airframe 10040) in ``workdir`` (default parameters)."""
    px4 = px4_folder()
    if not (_port_free(14540, socket.SOCK_DGRAM) and _port_free(14550, socket.SOCK_DGRAM)):
        raise RuntimeError("UDP 14540/14550 are taken: PX4 SITL runs one instance at a time")
    workdir.mkdir(parents=True, exist_ok=True)
    rootfs = workdir / "rootfs"
    rootfs.mkdir(exist_ok=True)
    binary = _px4_bin(px4, workdir)
    lat, lon, alt = home
    env = dict(
        os.environ,
        PX4_SYS_AUTOSTART="10040",
        PX4_SIMULATOR="sihsim",
        HEADLESS="1",
        PX4_SIM_SPEED_FACTOR=f"{speed_factor:g}",
        # SIH takes its home from SIH_LOC_LAT0 / _LON0, integers in degE7, which the startup
        # script sets from these (as they are: degrees would become -35e-7 degrees). Its home
        # altitude (SIH_LOC_H0) it keeps; the ENU frames start at the vehicle's own home.
        PX4_HOME_LAT=str(int(round(lat * 1e7))),
        PX4_HOME_LON=str(int(round(lon * 1e7))),
    )
    log_path = workdir / "px4.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen(
            [str(binary), "-d", "-w", str(rootfs), str(px4 / "etc")],
            cwd=rootfs, env=env, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )  # fmt: skip
    sitl = Sitl(
        "px4", proc, workdir, "udpin:127.0.0.1:14540", "udpin:127.0.0.1:14550",
        signal.SIGINT, log_path,
    )  # fmt: skip
    deadline = time.monotonic() + ready_timeout_s
    while "Startup script returned successfully" not in sitl.log_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            sitl.stop()
            raise RuntimeError(f"PX4 SITL did not start: {sitl.log_text()[-2000:]}")
        time.sleep(0.1)
    return sitl


def start_autopilot(flavor: str, workdir: Path, speedup: float = 5.0, **kw) -> Sitl:
    """``start_ardupilot`` or ``start_px4`` by flavor name."""
    if flavor == "ardupilot":
        return start_ardupilot(workdir, speedup, **kw)
    if flavor == "px4":
        return start_px4(workdir, speedup, **kw)
    raise ValueError(f"unknown autopilot {flavor!r} (ardupilot or px4)")
