"""Who may change what the robot does: model signatures (`signing`), the zenoh link's
certificates and access rules (`zenoh_tls`). docs/SECURITY.md describes the trust boundaries."""
