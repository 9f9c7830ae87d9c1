"""The browser view's HTTP server (gcs_plugin/ground/web.py) spoken to over loopback as a
browser would, with a real ground app and payload publisher behind it."""

from __future__ import annotations

import http.client
import json
from pathlib import Path

import pytest

from gcs_plugin.ground.rules import Fired
from tests.gcs._ground import publisher_and_ground


def _post(port: int, body: bytes, headers: dict[str, str]) -> tuple[int, dict]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        c.putrequest("POST", "/api/ack")
        for k, v in {"Content-Length": str(len(body)), **headers}.items():
            c.putheader(k, v)
        c.endheaders(body)
        r = c.getresponse()
        return r.status, json.loads(r.read())
    finally:
        c.close()


@pytest.mark.timeout(60)
def test_another_site_in_the_operators_browser_cannot_acknowledge_the_alerts(
        tmp_path: Path) -> None:
    with publisher_and_ground(tmp_path) as (_pub, app, web):
        app._raise([Fired("intruder_new", "uas1", "1", "uas1: new confirmed intruder #1", 1)])
        host = f"127.0.0.1:{web.port}"
        # WHEN a page of another site posts to the view: a fetch() or a form with a text/plain
        # body is sent without a CORS preflight, so the server is the only one to refuse it
        forged = [{"Content-Type": "text/plain", "Origin": "http://evil.example", "Host": host},
                  {"Content-Type": "text/plain", "Host": host},
                  {"Content-Type": "application/json", "Origin": "http://evil.example",
                   "Host": host}]
        codes = [_post(web.port, b'{"all": true}', h)[0] for h in forged]
        # THEN none is taken (before: each acknowledged every alert, silencing them)
        assert codes == [403, 403, 403]
        assert app.state.snapshot()["unacked"] == 1
        # AND the page's own request (same origin, application/json) is
        code, body = _post(web.port, b'{"all": true}', {
            "Content-Type": "application/json", "Origin": f"http://{host}", "Host": host})
        assert (code, body) == (200, {"acked": [1]})


@pytest.mark.timeout(60)
def test_a_content_length_that_is_not_a_number_gets_an_answer(tmp_path: Path) -> None:
    with publisher_and_ground(tmp_path) as (_pub, _app, web):
        c = http.client.HTTPConnection("127.0.0.1", web.port, timeout=5)
        c.putrequest("POST", "/api/ack")
        c.putheader("Content-Type", "application/json")
        c.putheader("Content-Length", "lots")
        c.endheaders()
        # THEN a 400 naming the problem (before: the handler raised, a traceback went to the
        # terminal and the connection closed without a reply)
        r = c.getresponse()
        assert r.status == 400 and "body of" in json.loads(r.read())["error"]
        c.close()
