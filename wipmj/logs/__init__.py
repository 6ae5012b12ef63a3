"""Logs and live views: MCAP channels, writer and reader, protobuf encoding, Rerun."""
