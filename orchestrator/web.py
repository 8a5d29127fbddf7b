"""`fetchcarry serve BATCH`: the web page where a person picks target and receptacle images.

Security: binds 127.0.0.1 unless told otherwise; every request must carry the batch's token (from
`fetchcarry serve`, which reads it from the store); images are looked up by id among the images that
episode's ask offered, never by a path from the URL, so nothing else on disk can be served.
"""

from __future__ import annotations

import html
import secrets
from pathlib import Path

from fastapi import FastAPI, Form, HTTPException, Query
from fastapi.responses import FileResponse, HTMLResponse

from orchestrator.asks import AskError, Asks
from orchestrator.store import Store

NONE = "none"
STYLE = """
body{font-family:sans-serif;margin:1.5em;max-width:1100px}
.grid{display:flex;flex-wrap:wrap;gap:8px}
.tile{border:3px solid #ccc;padding:3px;cursor:pointer;text-align:center}
.tile img{width:160px;height:160px;display:block}
input[type=radio]{display:none}
input[type=radio]:checked+.tile{border-color:#1a7f37;background:#dff5e3}
button{font-size:1.1em;padding:.4em 1.2em;margin-top:1em}
"""


def _page(title: str, body: str, status: int = 200) -> HTMLResponse:
    return HTMLResponse(f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
                        f"<style>{STYLE}</style></head><body>{body}</body></html>", status_code=status)


def create_app(store: Store, batch_id: str) -> FastAPI:
    asks = Asks(store)
    token = asks.token(batch_id)
    app = FastAPI(title="fetchcarry selection", docs_url=None, redoc_url=None, openapi_url=None)

    def check(given: str) -> None:
        if not secrets.compare_digest(given.encode(), token.encode()):
            raise HTTPException(status_code=403, detail="wrong or missing token")

    def check_batch(b: str) -> None:
        if b != batch_id:
            raise HTTPException(status_code=404, detail=f"this server serves batch {batch_id}")

    @app.get("/b/{b}", response_class=HTMLResponse)
    def index(b: str, token: str = Query("")):
        check(token)
        check_batch(b)
        pending = asks.pending(batch_id, "web")
        items = "".join(f"<li><a id='ep-{html.escape(a['episode_id'])}' href='/b/{b}/e/{html.escape(a['episode_id'])}"
                        f"?token={token}'>{html.escape(a['request']['instruction'])}</a></li>" for a in pending)
        return _page(f"batch {batch_id}", f"<h1>Batch {html.escape(batch_id)}</h1>"
                     f"<p>{len(pending)} episode(s) waiting for a choice. Reload to refresh.</p><ul>{items}</ul>")

    @app.get("/b/{b}/e/{episode}", response_class=HTMLResponse)
    def episode_page(b: str, episode: str, token: str = Query("")):
        check(token)
        check_batch(b)
        ask = asks.get(batch_id, episode)
        if ask is None or ask["channel"] != "web":
            raise HTTPException(status_code=404, detail="no such episode waiting for a choice")
        request = ask["request"]
        if ask["state"] != "waiting":
            return _page("closed", f"<p>This episode is {html.escape(ask['state'])}.</p>", 410)
        sections = []
        for mode in ("target", "receptacle"):
            tiles = []
            for rank, (image_id, _) in enumerate(request["rankings"][mode]["items"], 1):
                ident = html.escape(f"{mode}-{rank}")
                src = f"/b/{b}/img/{html.escape(episode)}/{html.escape(image_id)}?token={token}"
                tiles.append(f"<input type='radio' name='{mode}' id='{ident}' value='{html.escape(image_id)}' required>"
                             f"<label class='tile' for='{ident}'><img src='{src}' alt='{mode} rank {rank}'>"
                             f"rank {rank}</label>")
            tiles.append(f"<input type='radio' name='{mode}' id='{mode}-none' value='{NONE}'>"
                         f"<label class='tile' for='{mode}-none'><div style='width:160px;height:160px;"
                         f"line-height:160px'>none of these</div></label>")
            sections.append(f"<h2>Which image shows the {mode}?</h2><div class='grid'>{''.join(tiles)}</div>")
        body = (f"<h1>{html.escape(request['instruction'])}</h1>"
                f"<form method='post' action='/b/{b}/e/{html.escape(episode)}/choose'>"
                f"<input type='hidden' name='token' value='{token}'>{''.join(sections)}"
                f"<button id='submit' type='submit'>Send choice</button></form>")
        return _page(request["instruction"], body)

    @app.post("/b/{b}/e/{episode}/choose", response_class=HTMLResponse)
    def choose(b: str, episode: str, token: str = Form(""), target: str = Form(...), receptacle: str = Form(...)):
        check(token)
        check_batch(b)
        try:
            answer = asks.answer(batch_id, episode, None if target == NONE else target,
                                 None if receptacle == NONE else receptacle)
        except AskError as exc:
            raise HTTPException(status_code=400, detail=str(exc)) from None
        status = {"recorded": 200, "already recorded": 200, "conflict": 409, "expired": 410, "missing": 404}
        text = {"recorded": "Choice recorded: the robot goes on.",
                "already recorded": "This choice was already recorded.",
                "conflict": "A different choice was already recorded for this episode.",
                "expired": "Too late: this episode stopped waiting for a choice.",
                "missing": "No such episode is waiting for a choice."}[answer.status]
        back = f"<p><a href='/b/{b}?token={token}'>back to the batch</a></p>"
        return _page(answer.status, f"<p id='result'>{text}</p>{back}", status[answer.status])

    @app.get("/b/{b}/img/{episode}/{image_id}")
    def image(b: str, episode: str, image_id: str, token: str = Query("")):
        check(token)
        check_batch(b)
        ask = asks.get(batch_id, episode)
        offered = ask["request"]["images"] if ask else {}
        if image_id not in offered:
            raise HTTPException(status_code=404, detail="no such image in this episode")
        path = Path(offered[image_id]["path"])
        if not path.is_file():
            raise HTTPException(status_code=404, detail="image file is missing")
        return FileResponse(path)

    return app


def serve_url(host: str, port: int, batch_id: str, token: str) -> str:
    return f"http://{host}:{port}/b/{batch_id}?token={token}"
