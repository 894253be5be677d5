// The part of three.js the run report uses, bundled into one classic script that defines the
// global THREE (so that the report works from file://, where ES module imports are refused).
export * from "three";
export { OrbitControls } from "three/addons/controls/OrbitControls.js";
export { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
