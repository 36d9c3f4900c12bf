"""robosuite adapters: scripted experts, demonstration generation, replay and kinematics."""
