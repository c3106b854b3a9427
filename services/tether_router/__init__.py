"""`tether router`: a Zenoh router for runs that span machines (see docs/deploy.md)."""
