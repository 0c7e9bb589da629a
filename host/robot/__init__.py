"""The robot's companion app: serial link to the firmware, camera vision (floor tags, nest
beacon), the CPFA on the robot, localisation and the nest client (spec §6)."""
