"""The temporal codecs, one module each (each defines ``CODEC``, an instance of a
viewer/codec/base.py TemporalCodec); viewer/codec/registry.py lists them by name."""
