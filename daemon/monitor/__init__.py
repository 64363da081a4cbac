"""`lidarloc monitor`: a live fleet view in the browser, fed from Zenoh.

Layers, each one module:
  * `fleet`: the latest-only table of robots (pose, trail, corners, status, liveliness, map),
    written by the Zenoh feed and read by each browser's push loop; it knows no Zenoh and no HTTP;
  * `feed`: the Zenoh client session that fills the table (subscriptions, liveliness, map queries);
  * `server`: the aiohttp application: the static page and the WebSocket push channel;
  * `command`: the `lidarloc monitor` options (loopback checks) and the process lifecycle.
The page itself (`static/`) is plain HTML, CSS and JavaScript with no build step and nothing
fetched from elsewhere, so that it works on a robot network with no internet.
"""
