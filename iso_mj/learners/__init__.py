"""iso_mj.learners"""
