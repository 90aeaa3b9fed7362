"""Nested co-design: the plant/session protocol, the window schedule, the inner and outer loops."""
