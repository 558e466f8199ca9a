"""Built-in environment plugins (none registered yet: ManiSkill3 and PyBullet tasks land with the simulators)."""
