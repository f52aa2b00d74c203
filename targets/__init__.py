"""Hardware targets' plant sides (rig over MAVLink, flight through MAVSDK) and their emulator launcher."""
