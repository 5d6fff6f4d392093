"""The Net F/T configuration is bounded in time as a whole and checked for what its counts mean
(plugins/cellio/netft_config.py, docs/hardware.md "ATI Net F/T"): a configuration page dripping its bytes
is given up at the request's deadline, `pipeline ft read --timeout-s` covers the fetch, and counts per unit
outside 1..1e9 are refused from the box (exit 3) and from the recipe (exit 2). Real sockets on 127.0.0.1."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pydantic import ValidationError
from wire_helpers import wait_until

from earphone_plugins.cellio.netft import NetFtSensor
from earphone_plugins.cellio.netft_config import fetch
from earphone_plugins.cellio.netft_emulator import XML_TEMPLATE, RdtEmulator
from earphone_plugins.cellio.params import NetFtParams
from pipeline_core.errors import InfrastructureError

PIPELINE = str(Path(sys.executable).with_name("pipeline"))
PAGE = (b"HTTP/1.0 200 OK\r\nContent-Type: text/xml\r\n\r\n"
        + XML_TEMPLATE.format(status=0, fu_code=2, tu_code=3, fu="N", tu="N-m", tfx="0;0;0;0;0;0", cpf=1000000,
                              cpt=1000000, mr="130;130;400;10;10;10", filt=0, rate=1000).encode())


class DrippingBox:
    """An HTTP server on 127.0.0.1 answering every request with a valid netftapi2.xml at ``bytes_per_s``;
    records, per connection, how long the client stayed before it hung up."""

    def __init__(self, bytes_per_s: float = 2.0):
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/netftapi2.xml"
        self.stayed_s: list[float] = []
        self.stop = threading.Event()
        self.every_s = 2.0 / bytes_per_s
        self.thread = threading.Thread(target=self._serve, name="test-dripping-box", daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.srv.settimeout(0.1)
        while not self.stop.is_set():
            try:
                conn, _ = self.srv.accept()
            except TimeoutError:
                continue
            threading.Thread(target=self._drip, args=(conn,), daemon=True).start()

    def _drip(self, conn: socket.socket) -> None:
        t0 = time.monotonic()
        with conn:
            conn.recv(4096)  # the request
            conn.settimeout(self.every_s)
            for i in range(0, len(PAGE), 2):
                try:
                    if conn.recv(1) == b"":
                        break  # the client hung up
                except TimeoutError:
                    pass  # still there: the next 2 bytes
                except OSError:
                    break
                if self.stop.is_set():
                    return
                try:
                    conn.sendall(PAGE[i:i + 2])
                except OSError:
                    break
            self.stayed_s.append(time.monotonic() - t0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.srv.close()


@pytest.fixture
def box():
    b = DrippingBox()
    yield b
    b.close()


def test_a_dripping_configuration_page_is_given_up_at_the_request_deadline(box):
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match=r"no complete answer within 1 s \(connect, headers and body\)"):
        fetch(box.url, 1.0)
    took = time.monotonic() - t0
    assert 0.9 < took < 1.5, took
    assert wait_until(lambda: box.stayed_s, 2.0) and box.stayed_s[0] < 1.6  # the client hung up


def test_the_sensor_gives_up_a_dripping_box_within_http_timeout_s(box):
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match="no complete answer within 0.5 s"):
        NetFtSensor(NetFtParams(host="127.0.0.1", port=49152, config_url=box.url, http_timeout_s=0.5))
    assert time.monotonic() - t0 < 1.0


def test_ft_read_ends_within_timeout_s_when_the_configuration_drips(box):
    r = subprocess.run([PIPELINE, "ft", "read", "--address", "127.0.0.1:49152", "--http-port", str(box.port),
                        "--samples", "10", "--timeout-s", "2"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    assert "no complete answer within" in r.stderr and "Traceback" not in r.stderr
    # measured at the box, not including the process's start: the fetch's share of --timeout-s 2
    assert wait_until(lambda: box.stayed_s, 2.0) and box.stayed_s[0] < 2.5, box.stayed_s


@pytest.mark.parametrize("cpf, cpt", [("1e300", "1000000"), ("1000000", "1e-320"), ("0.5", "1000000"),
                                      ("1000000", "2e9"), ("nan", "1000000"), ("inf", "1000000")])
def test_implausible_counts_from_the_box_are_refused_with_exit_3(cpf, cpt):
    xml = XML_TEMPLATE.format(status=0, fu_code=2, tu_code=3, fu="N", tu="N-m", tfx="0;0;0;0;0;0", cpf=cpf,
                              cpt=cpt, mr="130;130;400;10;10;10", filt=0, rate=1000)
    emu = RdtEmulator(xml_override=xml)
    try:
        bad = "cfgcpf" if cpf != "1000000" else "cfgcpt"
        with pytest.raises(InfrastructureError, match=rf"<{bad}> is .*expected counts per unit from 1 to 1e\+09"):
            NetFtSensor(NetFtParams(host=emu.host, port=emu.port, config_url=emu.config_url))
        if cpf == "1e300":
            port = emu.config_url.split(":")[2].split("/")[0]
            r = subprocess.run([PIPELINE, "ft", "read", "--address", f"127.0.0.1:{emu.port}", "--http-port", port,
                                "--samples", "10"], capture_output=True, text=True, timeout=60)
            assert r.returncode == 3 and "<cfgcpf> is '1e300'" in r.stderr, r.stderr
    finally:
        emu.close()


@pytest.mark.parametrize("key, value", [("counts_per_force", 1e300), ("counts_per_torque", 1e-320),
                                        ("counts_per_force", 0.5), ("counts_per_torque", 2e9)])
def test_implausible_counts_in_the_recipe_are_refused(key, value):
    with pytest.raises(ValidationError, match=key):
        NetFtParams(host="127.0.0.1", **{key: value})
    NetFtParams(host="127.0.0.1", counts_per_force=1.0, counts_per_torque=1e9)  # the range's ends are taken
