// "Height field" display mode (Bando 2001 sec. 5.1 (3)): the mesh textured with the height field
// h in [0, 1] (1 = skin surface, furrows darker), unlit, as grey levels.
// Replaces the Light::Impl tag of VTK's polydata fragment shader. heightmap is a one-channel float texture.
  float skinH = clamp(texture(heightmap, tcoordVCVSOutput).r, 0.0, 1.0);
  fragOutput0 = vec4(vec3(skinH), opacity);
