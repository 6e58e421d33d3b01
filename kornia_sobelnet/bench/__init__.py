"""Evaluation protocols of the paper (Sec. V): homography (HPatches layout), multi-view poses, speed."""
