"""Small hand-written motion files shared by the format tests and the take tests."""

from __future__ import annotations

# Three joints with three different rotation orders, two End Sites, a nonzero root offset.
SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 5 -10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Foot
    {
      OFFSET 0 -10 0
      CHANNELS 3 Yrotation Zrotation Xrotation
      End Site
      {
        OFFSET 0 0 3
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.00833333
10 20 30 10 -20 30 40 50 60 -70 80 -90 15 -25 35
-1 0.5 2 0 0 0 0 0 0 0 0 0 0 0 0
"""
#: the rotation order of each joint of SMALL, as scipy names intrinsic orders
ORDERS = {"Hips": "ZYX", "Chest": "ZXY", "Leg": "XYZ", "Foot": "YZX"}
