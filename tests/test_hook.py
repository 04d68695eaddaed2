"""The reference-counted installation shared by the actuator callbacks and the warning handler."""

from __future__ import annotations

import pytest

from pneumarm._hook import SharedInstall


def test_first_user_installs_last_user_uninstalls_and_a_failed_install_counts_nobody() -> None:
    hook, calls = SharedInstall(), []

    def refuse() -> None:
        raise RuntimeError("busy")

    with pytest.raises(RuntimeError):
        hook.acquire(refuse)
    assert hook.users == 0
    hook.acquire(lambda: calls.append("install"), lambda: calls.append("join"))
    hook.acquire(lambda: calls.append("install"), lambda: calls.append("join"))
    hook.release(lambda: calls.append("uninstall"))
    assert calls == ["install", "join"] and hook.users == 1
    hook.release(lambda: calls.append("uninstall"))
    hook.release(lambda: calls.append("uninstall"))  # without users: nothing to do
    assert calls == ["install", "join", "uninstall"] and hook.users == 0
