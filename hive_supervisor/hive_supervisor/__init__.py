"""hive_supervisor"""
