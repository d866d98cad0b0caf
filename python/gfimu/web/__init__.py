"""gfimu-web: a live dashboard of gfimud in the browser (server.py).

The page (index.html, app.js, style.css in this folder) draws strip
charts of w, dw and a and the daemon's STATUS, fed by Server-Sent
Events; standard library only, nothing fetched from elsewhere.
"""

from .server import main

__all__ = ["main"]
