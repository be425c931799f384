"""The study's web layer as FastAPI routers, composed by `study.server.create_app`: the participant's pages
(`pages`), the game socket (`sockets`) and the admin API behind its token (`admin`). Each route reaches the
server's `Runtime` through `runtime_of`."""
