<?xml version="1.0"?>
<package format="2">
  <name>coman_like</name>
  <version>0.1.0</version>
  <description>A COMAN-like humanoid and its tilting board, written from the numbers in the project's data sheet.</description>
  <maintainer email="slopebal@example.org">slopebal_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
