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

#: A two-bone Acclaim skeleton (a leg: femur with three dofs, tibia with one), CMU's units.
TINY_ASF = """# a hand-written two-bone skeleton
:version 1.10
:name tiny
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lfemur
     direction 0 -1 0
     length 7
     axis 0 0 20 XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 2
     name ltibia
     direction 0 -1 0
     length 7.5
     axis 0 0 20 XYZ
    dof rx
    limits (-10.0 170.0)
  end
:hierarchy
  begin
    root lfemur
    lfemur ltibia
  end
"""

#: Two frames of TINY_ASF's skeleton, in degrees.
TINY_AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 1 15 2 3 4 5
lfemur 10 -5 3
ltibia 30
2
root 1.1 15 2.2 3 4 5
lfemur 11 -5 3
ltibia 31
"""
