"""iso_mj.experiment"""
