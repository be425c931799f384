"""The human study: people play Overcooked in real time with trained agents (or with each other) in a browser,
answer the paper's Likert questions, and their games become trajectory files for BC and GAMMA-HA.

    config.py    the study protocol, read from TOML and validated
    agents.py    agent sources (gamma_coop.sources, paths kept under the agent roots) -> Partner + params
    protocol.py  the pages a participant goes through, counterbalanced round orders, survey validation
    game.py      one real-time game: fixed ticks, the human's latest key, the agent computed off the event loop
    storage.py   SQLAlchemy tables (GameRecord, ...); a writer thread that commits every game's steps as played
    errors.py    what the study refuses, each with its HTTP status
    participants.py  enrolment, pages, form submissions;  games.py  live games, the human-human lobby
    pool.py      the agents and game engines, compiled before the server opens
    messages.py  websocket messages: parsing, rate limit, the outbox
    server.py    the FastAPI app: routes only (pages, the game websocket, admin endpoints)
    export.py    complete games -> the trajectory store;  report.py  scores, tests and Likert plots
    bench.py     the load benchmark (concurrent scripted participants over loopback)
"""
