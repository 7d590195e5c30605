"""iso_mj.viz"""
