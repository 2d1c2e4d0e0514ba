// The parts of three.js the animation page uses, bundled into one script that defines the
// global MDV (medideform viewer): the page inlines it, so it opens from file:// offline.
export {
  AnimationMixer, Box3, Color, DirectionalLight, DoubleSide, HemisphereLight, LoopRepeat,
  MeshStandardMaterial, PerspectiveCamera, Scene, SRGBColorSpace, Vector3, WebGLRenderer,
  REVISION,
} from 'three';
export { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
