"""How the boat's processes speak: the topic registry, the Zenoh link, the REST uplink, MCAP
recording and replay, and the verified execution package."""
