"""Everything Tether says on Zenoh: key expressions, configuration, the wire codec."""
