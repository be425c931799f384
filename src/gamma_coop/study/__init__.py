"""The human study: people play Overcooked in real time with trained agents (or with each other) in a browser,
answer the paper's Likert questions, and their games become trajectory files for BC and GAMMA-HA.

    config.py    the study protocol, read from TOML and validated
    agents.py    agent sources ("population:DIR[:MEMBER]", "scripted:random", ...) -> Partner + params
    protocol.py  the pages a participant goes through, counterbalanced round orders, survey validation
    game.py      one real-time game: fixed ticks, the human's latest key, the agent computed off the event loop
    storage.py   SQLAlchemy tables; a writer thread that commits every game's steps as they are played
    server.py    the FastAPI app: pages, the game websocket, admin endpoints
    export.py    complete games -> the trajectory store;  report.py  scores, tests and Likert plots
    bench.py     the load benchmark (concurrent scripted participants over loopback)
"""
