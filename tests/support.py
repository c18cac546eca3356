"""Helpers shared by the tests that drive FMUs through fmpy directly."""

from __future__ import annotations

from pathlib import Path


def fmi2_slave(fmu: Path, instance_name: str, messages: list | None = None):
    """An instantiated fmpy FMU2Slave of ``fmu`` and its {name: value reference}.

    ``messages``: the logger appends (status, message) to it (the callbacks stay alive as
    long as the slave); None: fmpy's default callbacks."""
    from fmpy import calloc, extract, free, read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
    if messages is None:
        slave.instantiate()
    else:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: messages.append((status, msg.decode())))
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        slave.instantiate(callbacks=callbacks)
        slave._callbacks = callbacks  # keep the logger alive as long as the slave
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def default_sigint() -> None:
    """``preexec_fn`` for a child that a test interrupts with SIGINT: a shell without job
    control starts background commands with SIGINT ignored, and an ignored signal stays
    ignored across exec (Python then installs no KeyboardInterrupt handler), so a suite
    run as ``cmd &`` would see the child ignore the test's Ctrl-C."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_cpu(proc, seconds: float, timeout: float = 120.0) -> float:
    """Wait until the child ``proc`` has used ``seconds`` of CPU time (Linux: utime +
    stime from /proc/PID/stat), or ``timeout`` s of wall time; returns the CPU time used.
    A test that interrupts a run "well into its work" waits for the work, not for a wall
    time that a loaded machine (the suite on every core) stretches: a fixed 8 s sleep
    sent the Ctrl-C before the measurement had begun."""
    import os
    import time

    tick = os.sysconf("SC_CLK_TCK")
    end = time.monotonic() + timeout
    used = 0.0
    while time.monotonic() < end and proc.poll() is None:
        with open(f"/proc/{proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        used = (int(fields[11]) + int(fields[12])) / tick  # utime, stime (fields 14, 15)
        if used >= seconds:
            break
        time.sleep(0.1)
    return used


def interrupt(proc, timeout: float):
    """Ctrl-C (SIGINT) to ``proc`` and its (stdout, stderr) once it has ended; killed,
    and the timeout raised, if it has not ended within ``timeout`` seconds."""
    import signal
    import subprocess

    proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
