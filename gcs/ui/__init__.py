"""The operator view: a read-only web page of a flight, live (``gcs fly --ui``) or replayed (``gcs view LOG``).

One stream feeds it either way: the flight log's records. Live, :meth:`gcs.fly.log.FlightLog.tap`
hands each record to a :class:`~gcs.ui.hub.Hub` the moment it is on disk; replayed, the records are
read back from the file. The hub projects positions into the fence's local metric frame
(:mod:`gcs.ui.records`), keeps the backlog for late-joining browsers, recomputes the report's coverage
series after every period, and fans the records out over server-sent events (:mod:`gcs.ui.server`).
The page (``static/``, plain JS + canvas, no build step, no CDN) renders them with one code path.
"""
