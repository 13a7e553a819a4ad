"""The prompt test set: (prompt, expected action). Synonyms, inflections, typos, long sentences,
several verbs (the first action mentioned wins), negation, and subjects of every morphology.
Some wordings are deliberately absent from the word rules and need the embedding fallback."""

CASES = [
    # walk
    ("a dog walking", "walk"), ("A man walks slowly down the street", "walk"),
    ("the robot strolls through the park", "walk"), ("a penguin waddling on ice", "walk"),
    ("soldier marching proudly", "walk"), ("an old man limps along", "walk"),
    ("a cat tiptoeing across the table", "walk"), ("the elephant trudged through the mud", "walk"),
    ("a girl wandering around the garden, looking at flowers", "walk"),
    ("walk backwards", "walk"), ("a tired knight walking in a circle", "walk"),
    ("the horse is walkng", "walk"), ("a bear ambling through the forest", "walk"),
    ("a duck walking to the pond", "walk"), ("a man taking a leisurely stroll", "walk"),
    # run
    ("a dog running happily", "run"), ("the kid ran as fast as he could", "run"),
    ("a cheetah sprinting across the savanna", "run"), ("a horse galloping", "run"),
    ("jogging in the morning", "run"), ("a fox dashing into the woods", "run"),
    ("the puppy is runing around", "run"), ("a man racing to catch the bus", "run"),
    ("a scared mouse scurries away", "run"), ("athlete sprints quickly", "run"),
    ("a pony trotting along the fence", "run"), ("a zombie chasing someone", "run"),
    # jump
    ("a rabbit jumping", "jump"), ("a big jump", "jump"), ("the cat leaps onto the sofa", "jump"),
    ("a girl jumping up and down excitedly", "jump"), ("a frog leapt into the water", "jump"),
    ("a kid jumpping on a trampoline", "jump"), ("the lamp jumps", "jump"),
    ("a tiger pounces on its prey", "jump"), ("a dolphin jumping out of the water", "jump"),
    # hop
    ("a bunny hopping", "hop"), ("a kangaroo bouncing across the outback", "hop"),
    ("a lamp hops forward", "hop"), ("a little girl skipping happily", "hop"),
    ("a bird hops on one foot", "hop"), ("hop hop hop", "hop"),
    # wave
    ("a boy waving hello", "wave"), ("the robot waves goodbye", "wave"),
    ("a woman greets her friend", "wave"), ("say hello to everyone", "wave"),
    ("a dog waving its paw", "wave"), ("the soldier salutes", "wave"),
    ("a lamp waving at the camera", "wave"), ("an octopus waving its arms", "wave"),
    # dance
    ("a man dancing", "dance"), ("a robot dances to disco music", "dance"),
    ("a bear doing the moonwalk", "dance"), ("the girl is breakdancing on the street", "dance"),
    ("a chicken boogie", "dance"), ("an alien grooving to the beat", "dance"),
    ("a cat danced wildly at the party", "dance"), ("a clown doing a silly dance", "dance"),
    # fly
    ("a bird flying", "fly"), ("an eagle soaring over the mountains", "fly"),
    ("a butterfly fluttering", "fly"), ("the dragon flew across the sky", "fly"),
    ("a parrot flapping its wings", "fly"), ("a hummingbird hovering near a flower", "fly"),
    ("a seagull gliding above the sea", "fly"), ("a bat flies at night", "fly"),
    # swim
    ("a fish swimming", "swim"), ("a shark swam slowly", "swim"),
    ("a dolphin gliding through the waves", "swim"), ("the turtle paddles in the pond", "swim"),
    ("a goldfish swims in circles", "swim"), ("a whale diving into the deep ocean", "swim"),
    ("a fish exploring the coral reef", "swim"),
    # wag
    ("a dog wagging its tail", "wag"), ("a happy puppy wags", "wag"),
    ("a wet dog shaking off water", "wag"), ("the fish wiggles", "wag"),
    ("a cat shaking", "wag"),
    # spin
    ("a ballerina spinning", "spin"), ("a dog chasing its tail", "spin"),
    ("the robot turns around", "spin"), ("a dancer performing a pirouette", "spin"),
    ("a top spinning quickly", "spin"), ("the chair rotates", "spin"), ("turning left", "spin"),
    ("a girl twirling in her dress", "spin"),
    # nod
    ("a man nodding", "nod"), ("the owl nods its head", "nod"), ("a knight bows to the king", "nod"),
    ("a lamp bowing", "nod"), ("the student nodded in agreement", "nod"),
    ("a butler bowing down politely", "nod"),
    # kick
    ("a man kicking a ball", "kick"), ("a karate kid kicks high", "kick"),
    ("a horse kicking", "kick"), ("a soccer player kicked the ball hard", "kick"),
    ("a ninja doing a kick", "kick"),
    # punch
    ("a boxer punching", "punch"), ("a boxer throwing jabs", "punch"),
    ("the robot hits the wall", "punch"), ("a man strikes with his fist", "punch"),
    ("a cat swatting a fly", "punch"), ("two knights fighting", "punch"),
    ("a kangaroo punches", "punch"),
    # sway
    ("a tree swaying in the wind", "sway"), ("a lamp bending", "sway"),
    ("a flower swaying gently", "sway"), ("a drunk man swaying", "sway"),
    ("the man leans to the side", "sway"), ("rocking back and forth", "sway"),
    ("a plant bends over", "sway"),
    # crawl
    ("a baby crawling", "crawl"), ("a soldier crawls under the wire", "crawl"),
    ("a cat creeping towards a bird", "crawl"), ("a lizard crawling on a rock", "crawl"),
    ("a tiger stalking its prey", "crawl"), ("a thief sneaking into a house", "crawl"),
    # idle
    ("a dog standing", "idle"), ("a man waiting for the bus", "idle"),
    ("a cat sitting still", "idle"), ("the robot is not running, just standing there", "idle"),
    ("an owl looking around", "idle"), ("a sleeping dog", "idle"), ("xyzzy plugh", "idle"),
    ("a lamp", "idle"), ("a statue of a horse", "idle"),
    # several verbs, long sentences
    ("a dog walks to the door and then starts barking", "walk"),
    ("after a long day the tired man slowly walks home while his dog runs beside him", "walk"),
    ("the happy girl jumps and then dances with her friends at the birthday party", "jump"),
    ("a bird takes off from the branch and flies away into the distance", "fly"),
]

# Written after the rules were tuned on CASES and never tuned on: an honest accuracy estimate.
HELDOUT = [
    ("a puppy zooming around the yard", "run"), ("an astronaut floating in space", "swim"),
    ("the teapot tips over to pour", "sway"), ("a goat bounding up the hill", "hop"),
    ("a seal flopping along the beach", "crawl"), ("a crow circling overhead", "fly"),
    ("grandpa shuffles to the kitchen", "walk"), ("a monkey swinging from a branch", "sway"),
    ("a chicken pecking at the ground", "nod"), ("a cat stretching lazily", "idle"),
    ("a robot doing the robot dance", "dance"), ("a wrestler slamming his opponent", "punch"),
    ("a toddler taking its first steps", "walk"), ("a deer fleeing from a wolf", "run"),
    ("a jellyfish drifting in the current", "swim"), ("the flag flutters in the wind", "fly"),
    ("a kid doing jumping jacks", "jump"), ("a goalkeeper punting the ball", "kick"),
    ("a dog rolling over", "spin"), ("a sunflower turning toward the sun", "sway"),
    ("an owl blinking slowly", "idle"), ("a man hurrying to work", "run"),
    ("a lizard scuttling over the rocks", "run"), ("a ballerina leaping across the stage", "jump"),
    ("a bear greeting the visitors", "wave"),
]

# A second untuned batch, written after the first held-out measurement.
HELDOUT += [
    ("a horse prancing in the meadow", "walk"), ("a boy skateboarding down the road", "walk"),
    ("a cat pawing at a toy", "punch"), ("a giraffe bending down to drink", "sway"),
    ("a parrot bobbing its head to music", "dance"), ("the shark circles its prey", "swim"),
    ("a rooster strutting around the farm", "walk"), ("an excited dog leaping for a frisbee", "jump"),
    ("a frog hopping from lily pad to lily pad", "hop"), ("a girl doing a cartwheel", "spin"),
    ("a soldier standing at attention", "idle"), ("a moth fluttering around a lamp", "fly"),
    ("a snake slithering through the grass", "crawl"), ("a baby waving its rattle", "wave"),
    ("a cowboy riding into the sunset", "walk"), ("a boxer dodging and weaving", "sway"),
    ("a grandma knitting in her chair", "idle"), ("a bull charging at the matador", "run"),
    ("a duck paddling across the pond", "swim"), ("a happy dog greeting its owner", "wave"),
    ("a pony kicking up its hind legs", "kick"), ("the robot bows to the crowd", "nod"),
    ("a tree bending in a storm", "sway"), ("an ice skater twirling on the rink", "spin"),
    ("a puppy tumbling down the hill", "spin"),
]
