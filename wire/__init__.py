"""The shared wire layer: what crosses the network between coordinator, workers and users.

``protocol`` owns every byte on the wire (key expressions, message types, their
encoding and checks); ``zconf`` the Zenoh connection flags every networked
process shares.  It imports nothing of ours but ``wcore``.
"""
