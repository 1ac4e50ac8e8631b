# The producer of a sample: its kind and an instance number (two planners during a hot swap have different instances).
# A `ProducerKind` as `u32`.
uint32 kind
uint32 instance
