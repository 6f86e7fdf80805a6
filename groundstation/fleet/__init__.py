"""The four vehicles and the payload state source over MAVSDK (see README.md)."""
