"""Offline Meshcat pages: a scene written as one self-contained HTML file, with no server.

meshcat-python's ``Visualizer.static_html()`` asks the visualizer's window for the scene. With
meshcat's own ``ViewerWindow`` that means a ZMQ server process, which answers with the viewer's
``main.min.js`` inlined and one base64 msgpack blob per stored command. A server costs a
``meshcat-server`` child process (``start_new_session=True``, so it survives a crashed test;
meshcat kills it only ``atexit``) and, in meshcat 0.3.2, a ``Visualizer.close()`` that raises
(``ViewerWindow`` has no ``close``).

:class:`StaticWindow` is the window without the process: it hands every command, as the
frames ``ViewerWindow.send`` would put on the socket, to meshcat's own server object
(``meshcat.servers.zmqserver.ZMQWebSocketBridge.handle_zmq``), created without its sockets and
web server. So the scene tree follows meshcat's update rules and the page is meshcat's template,
not a copy of them (``tests/test_replay.py`` checks it byte for byte against a real server).

>>> import meshcat
>>> from walkbmi.viz import StaticWindow
>>> vis = meshcat.Visualizer(window=StaticWindow())
>>> vis["box"].set_object(meshcat.geometry.Box([0.1, 0.2, 0.3]))
>>> html = vis.static_html()          # or write_page("box.html", vis)
>>> "new MeshCat.Viewer(" in html
True
"""
from __future__ import annotations

from pathlib import Path


class _Reply:
    """What the bridge answers on its (REP) socket: the last message, kept for the caller."""

    def __init__(self):
        self.last = b""

    def send(self, data: bytes) -> None:
        self.last = data


class StaticWindow:
    """In-process stand-in for meshcat's ``ViewerWindow``: no server, no socket, no browser.

    ``meshcat.Visualizer(window=StaticWindow())`` accepts every scene command, and
    ``Visualizer.static_html()`` returns the page meshcat's server would return.

    Raises
    ------
    RuntimeError
        From ``open``, ``wait``, ``get_image`` and ``request_web_url``: there is nothing to open.

    Examples
    --------
    >>> import meshcat
    >>> from walkbmi.viz import StaticWindow
    >>> vis = meshcat.Visualizer(window=StaticWindow())
    >>> vis["a/b"].set_property("visible", False)
    >>> len(vis.window.commands())
    1
    """

    def __init__(self):
        from meshcat.servers.tree import SceneTree
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        # meshcat's server object without its __init__ (which binds a ZMQ socket and a web
        # port): handle_zmq only needs the tree, the (empty) websocket pool and a reply socket.
        bridge = object.__new__(ZMQWebSocketBridge)
        bridge.tree = SceneTree()
        bridge.websocket_pool = set()
        bridge.zmq_socket = _Reply()
        self._bridge = bridge
        self.server_proc = None  # nothing to close
        self.web_url = None

    def _request(self, frames) -> bytes:
        self._bridge.handle_zmq(frames)
        return self._bridge.zmq_socket.last

    def send(self, command) -> None:
        """Apply one meshcat command to the scene tree (as ``ViewerWindow.send`` would).

        Parameters
        ----------
        command : meshcat.commands.SetObject, SetTransform, SetProperty, ...
            Any command a ``meshcat.Visualizer`` sends to its window.

        Raises
        ------
        ValueError
            If meshcat's server object refuses the command.

        Examples
        --------
        >>> import meshcat.commands
        >>> from walkbmi.viz import StaticWindow
        >>> window = StaticWindow()
        >>> window.send(meshcat.commands.SetProperty("visible", False, "/meshcat/a"))
        >>> len(window.commands())
        1
        """
        import umsgpack

        data = command.lower()
        reply = self._request([data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                               umsgpack.packb(data)])
        if reply != b"ok":
            raise ValueError(f"meshcat refused a {data['type']!r} command: {reply!r}")

    def commands(self) -> list[bytes]:
        """The stored msgpack commands, in the order the page replays them.

        Returns
        -------
        list of bytes
            One msgpack blob per object, property, transform and animation of the scene tree.

        Examples
        --------
        >>> import meshcat
        >>> from walkbmi.viz import StaticWindow
        >>> vis = meshcat.Visualizer(window=StaticWindow())
        >>> vis["box"].set_object(meshcat.geometry.Box([0.1, 0.2, 0.3]))
        >>> vis["box"].set_transform(np.eye(4))
        >>> len(vis.window.commands())
        2
        """
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self._bridge.tree):
            if node.object is not None:
                out.append(node.object)
            out += node.properties
            out += [b for b in (node.transform, node.animation) if b is not None]
        return out

    def get_scene(self) -> str:
        """The self-contained HTML of ``static_html()`` (viewer JS inlined).

        Returns
        -------
        str
            meshcat's page, with one base64 msgpack blob per stored command.

        Examples
        --------
        >>> from walkbmi.viz import StaticWindow
        >>> "new MeshCat.Viewer(" in StaticWindow().get_scene()
        True
        """
        return self._request([b"get_scene"]).decode("utf-8")

    def _no_browser(self, *args, **kwargs):
        """Refuse: a static window has no server or browser to open, wait for or capture.

        This is ``open``, ``wait``, ``get_image`` and ``request_web_url``.

        Parameters
        ----------
        *args, **kwargs
            Whatever meshcat passes; ignored.

        Returns
        -------
        NoReturn
            It always raises.

        Raises
        ------
        RuntimeError
            Always: use ``static_html()`` (or :func:`write_page`) instead.

        Examples
        --------
        >>> from walkbmi.viz import StaticWindow
        >>> try:
        ...     StaticWindow().open()
        ... except RuntimeError as exc:
        ...     print(exc)
        StaticWindow has no server or browser; use static_html()
        """
        raise RuntimeError("StaticWindow has no server or browser; use static_html()")

    open = wait = get_image = request_web_url = _no_browser

    def close(self) -> None:
        """Nothing to close (``Visualizer.close()`` calls this).

        Examples
        --------
        >>> import meshcat
        >>> from walkbmi.viz import StaticWindow
        >>> meshcat.Visualizer(window=StaticWindow()).close()
        """


def with_caption(html: str, caption: str) -> str:
    """The page with ``caption`` as its title and as a line of text over the viewer.

    Parameters
    ----------
    html : str
        A page from ``static_html()``.
    caption : str
        Plain text (escaped here).

    Returns
    -------
    str

    Examples
    --------
    >>> from walkbmi.viz import with_caption
    >>> page = with_caption("<head><title>MeshCat</title></head><body>", "a < b")
    >>> "<title>a &lt; b</title>" in page, '<div style=' in page
    (True, True)
    """
    import html as html_lib

    text = html_lib.escape(caption)
    style = ("position:absolute;bottom:8px;left:12px;max-width:70%;z-index:10;font:13px sans-serif;"
             "background:rgba(255,255,255,0.8);padding:2px 6px")
    html = html.replace("<title>MeshCat</title>", f"<title>{text}</title>", 1)
    return html.replace("<body>", f'<body>\n<div style="{style}">{text}</div>', 1)


def write_page(path, vis, caption: str | None = None) -> Path:
    """Write ``vis.static_html()`` to ``path`` (parent folders created).

    Parameters
    ----------
    path : str or Path
    vis : meshcat.Visualizer
        Typically ``meshcat.Visualizer(window=StaticWindow())``.
    caption : str, optional
        A line of text shown over the viewer (:func:`with_caption`).

    Returns
    -------
    Path
        The file written. It plays offline: the viewer's JavaScript (0.85 MB) is inlined.

    Examples
    --------
    >>> import meshcat, tempfile
    >>> from pathlib import Path
    >>> from walkbmi.viz import StaticWindow, write_page
    >>> vis = meshcat.Visualizer(window=StaticWindow())
    >>> out = write_page(Path(tempfile.mkdtemp()) / "empty.html", vis)
    >>> out.stat().st_size > 500_000
    True
    """
    html = vis.static_html()
    if caption:
        html = with_caption(html, caption)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html, encoding="utf-8")
    return out
