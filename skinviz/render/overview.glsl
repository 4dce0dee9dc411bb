// "Overview" display mode (Bando 2001 sec. 5.1 (3)): the smooth-shaded mesh in the skin material.
// Replaces the Light::Impl tag of VTK's polydata fragment shader: the same skinShade as Wrinkles mode with the interpolated vertex
// normal (VTK's normalVCVSOutput: normalised, flipped on back faces) instead of the normal map,
// written through skinDisplay (srgb.glsl) as in Wrinkles mode.
  vec3 skinV = cameraParallel != 0 ? vec3(0.0, 0.0, 1.0) : normalize(-vertexVC.xyz);
  fragOutput0 = vec4(skinDisplay(skinShade(normalVCVSOutput, skinLightDir, skinV)), opacity);
