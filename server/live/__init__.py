"""Live executions: states in from boats (REST or Zenoh), stored once, streamed to maps.

`hub` wakes a process's streams, `states` stores and reads the states, `zenoh_bridge` is the
server as a Zenoh peer; the HTTP and WebSocket routes are `server.live.routes`.
"""
