"""swarm_sim"""
