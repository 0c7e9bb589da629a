"""harvester's host side: the robot's companion app and the nest server."""
